"""The wall clock of every agent and bridge process, with an optional offset for rehearsing bad clocks.

A robot computer without a real-time clock (a Raspberry Pi) boots with its clock years behind until NTP
steps it, and one with a bad RTC may run minutes ahead. The runtime must not care (receivers measure each
sender's clock offset, :mod:`agent.peers`); to rehearse it on one machine, set
``TRIFORM_CLOCK_OFFSET_S`` for the processes to shift:

- ``600``: every agent and bridge reads a wall clock 600 s ahead (negative: behind);
- ``tb3_0=600,tb3_2=-600``: the agent and the bridge of ``tb3_0`` (one robot computer) run 10 min ahead,
  those of ``tb3_2`` 10 min behind, every other robot on the true clock.

Every stamp an agent or bridge writes and every wall time it reads on receipt comes from :func:`wall_clock`,
which reads the variable once per process; monotonic clocks (ages, rates, latency) are never shifted.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from typing import Final

from agent.codec import NAME_RE
from agent.defaults import NS
from agent.errors import ConfigError

CLOCK_OFFSET_ENV: Final = "TRIFORM_CLOCK_OFFSET_S"
MAX_OFFSET_S: Final = 100 * 365 * 86_400.0
"""Largest offset (s) the rehearsal accepts: a century either way (a clock at the 1970 epoch is 56 years behind)."""

WallClock = Callable[[], int]
"""``() -> ns since the Unix epoch``."""


def parse_offsets(text: str) -> dict[str, float]:
    """``"600"`` -> ``{"*": 600.0}``; ``"tb3_0=600,tb3_2=-600"`` -> per robot; :class:`ConfigError` if malformed."""
    out: dict[str, float] = {}
    problems: list[str] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        name, sep, value = part.rpartition("=")
        name = name.strip() if sep else "*"
        if name != "*" and not NAME_RE.match(name):
            problems.append(f"{name!r} is not a robot name")
            continue
        try:
            offset = float(value)
        except ValueError:
            problems.append(f"{value.strip()!r} is not a number of seconds")
            continue
        if not (math.isfinite(offset) and abs(offset) <= MAX_OFFSET_S):
            problems.append(f"{name}: {value.strip()} s is not a finite offset within a century")
            continue
        out[name] = offset
    if problems:
        raise ConfigError(f"${CLOCK_OFFSET_ENV}", problems)
    return out


def offset_ns(robot: str | None, env: Mapping[str, str] | None = None) -> int:
    """The rehearsal offset (ns) of ``robot``'s processes from ``$TRIFORM_CLOCK_OFFSET_S`` (0 when unset)."""
    offsets = parse_offsets((os.environ if env is None else env).get(CLOCK_OFFSET_ENV, ""))
    seconds = offsets.get(robot or "*", offsets.get("*", 0.0))
    return round(seconds * NS)


def wall_clock(robot: str | None, env: Mapping[str, str] | None = None) -> WallClock:
    """The wall clock (ns since the Unix epoch) of ``robot``'s agent and bridge: ``time.time_ns`` plus its offset."""
    shift = offset_ns(robot, env)
    if shift == 0:
        return time.time_ns

    def shifted() -> int:
        return time.time_ns() + shift

    return shifted
