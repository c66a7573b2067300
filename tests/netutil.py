"""Real Zenoh routers and sessions on loopback for tests: free ports, no multicast, closed on exit."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from agent.zconfig import Mode, TlsSettings, build_config
from simfleet.fleet import free_port
from tests import loopback

__all__ = ["GIVE_UP_CONNECTING", "free_port", "router_and_client", "wait_for", "zenoh_session"]


def wait_for(cond: Callable[[], bool], timeout: float = 20.0, what: str = "condition") -> None:
    """Poll ``cond`` until true; fail naming ``what`` after ``timeout`` s (generous: the machine may be loaded)."""
    if not loopback.wait_for(cond, timeout):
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
