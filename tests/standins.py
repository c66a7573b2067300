"""Checks made from a TurtleBot3 stand-in's side: what the robot itself was sent."""

from __future__ import annotations

import time

from simfleet.standins.tb3 import Tb3StandIn
from tests.loopback import must_happen

SLACK_S = 0.5
"""Allowance on top of a timeout: one bridge tick (50 ms), delivery, and a loaded 2-core machine."""

HELD_COMMANDS = 20
"""Commands after the first zero that must all be zero too: a second of the watchdog's ticks at 20 Hz."""


def moving(robot: Tb3StandIn) -> bool:
    """The robot was sent a non-zero command in the last 0.3 s."""
    t = robot.commands.last_nonzero_monotonic
    return t is not None and time.monotonic() - t < 0.3


def stopped_within(robot: Tb3StandIn, since: float, timeout_s: float) -> float:
    """Seconds from ``since`` to the first zero command; asserts that it came in time and that it stayed zero."""
    must_happen(lambda: any(t > since and v == 0.0 and w == 0.0 for t, v, w in robot.commands.history), timeout=10.0,
             what=f"a zero command to {robot.spec.name}")  # fmt: skip
    history = [h for h in robot.commands.history if h[0] > since]
    first_zero = next(t for t, v, w in history if v == 0.0 and w == 0.0)
    delay = first_zero - since
    assert delay <= timeout_s + SLACK_S, f"{robot.spec.name} got zero velocity {delay:.2f} s after, not {timeout_s}"

    def held_zero() -> bool:
        after = [(v, w) for t, v, w in robot.commands.history if t > first_zero]
        driven = [c for c in after if c != (0.0, 0.0)]
        assert not driven, f"{robot.spec.name} was driven again: {driven[:5]}"
        return len(after) >= HELD_COMMANDS

    must_happen(held_zero, timeout=20.0, what=f"{HELD_COMMANDS} more commands to {robot.spec.name}")
    assert robot.applied == (0.0, 0.0)
    return delay
