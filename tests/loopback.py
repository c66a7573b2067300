"""Real Zenoh on loopback for tests: routers and sessions on free ports (no multicast), closed on exit; polling."""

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
    "put_until",
    "router_and_client",
    "router_session",
    "wait_for",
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


def wait_for(cond: Callable[[], bool], timeout_s: float = 20.0, period_s: float = 0.02) -> bool:
    """Poll ``cond`` until it holds or ``timeout_s`` passes (robust under CPU load; never a bare sleep)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(period_s)
    return cond()


def put_until(put: Callable[[], None], cond: Callable[[], bool], timeout_s: float = 20.0) -> bool:
    """Call ``put`` every 20 ms until ``cond`` holds: for the first message, before routes are known."""

    def step() -> bool:
        put()
        return cond()

    return wait_for(step, timeout_s)


def must_happen(cond: Callable[[], bool], timeout: float = 20.0, what: str = "condition") -> None:
    """Poll ``cond`` until true; fail naming ``what`` after ``timeout`` s (generous: the machine may be loaded)."""
    if not wait_for(cond, timeout):
        raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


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
