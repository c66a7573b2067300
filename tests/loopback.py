"""Real Zenoh on loopback for tests: a router session on a free port, and client sessions joining it."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from agent.transport import Transport
from agent.zconfig import build_config
from simfleet.fleet import free_port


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
