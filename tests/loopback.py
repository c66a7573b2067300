"""Real Zenoh on loopback for tests: routers and sessions on free ports (no multicast), closed on exit; the one
polling helper, :func:`must_happen`."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from agent.transport import Transport
from agent.zconfig import Mode, TlsSettings, build_config
from simfleet.launch.processes import free_port

__all__ = [
    "GIVE_UP_CONNECTING",
    "client",
    "free_port",
    "must_happen",
    "router_and_client",
    "router_session",
    "zenoh_session",
]


@contextmanager
def router_session() -> Iterator[str]:
    """An in-process Zenoh router on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Transport(build_config("router", listen=[endpoint]), "test router"):
        yield endpoint


def client(endpoint: str, name: str = "test") -> Transport:
    return Transport(build_config("client", connect=[endpoint]), name)


def must_happen(cond: Callable[[], bool], timeout: float = 20.0, what: str = "condition") -> None:
    """Poll ``cond`` every 20 ms until true; fail naming ``what`` after ``timeout`` s (generous: the machine may be
    loaded). The one way tests wait: on an observable event (matching status, a counter, a token), never a sleep.
    An ``AssertionError`` raised by ``cond`` ends the wait at once (an invariant checked while waiting)."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() >= end:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.02)


@contextmanager
def zenoh_session(
    mode: Mode,
    *,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    tls: TlsSettings | None = None,
    access_control: dict[str, Any] | None = None,
    overrides: dict[str, str] | None = None,
) -> Iterator[Any]:
    """An open Zenoh session (a router when ``mode == "router"``), closed when the block ends.

    ``overrides`` (JSON5 values by config path) adjust the built configuration, e.g. a finite connect timeout.
    """
    import zenoh

    config = build_config(mode, connect=connect, listen=listen, tls=tls, access_control=access_control)
    for path, value in (overrides or {}).items():
        config.insert_json5(path, value)
    session: Any = zenoh.open(config)
    try:
        yield session
    finally:
        session.close()


GIVE_UP_CONNECTING = {"connect/timeout_ms": "3000", "connect/exit_on_failure": "true"}
"""Overrides for a client that must fail to connect: ``zenoh.open`` raises after 3 s instead of retrying forever."""


@contextmanager
def router_and_client(port: int | None = None) -> Iterator[tuple[Any, Any, str]]:
    """A router on a free loopback port and one client session connected to it: ``(router, client, endpoint)``."""
    endpoint = f"tcp/127.0.0.1:{port or free_port()}"
    with zenoh_session("router", listen=[endpoint]) as router, zenoh_session("client", connect=[endpoint]) as client:
        yield router, client, endpoint
