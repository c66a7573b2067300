"""The fixed-rate loop of every triform process: the agent's control period, the bridge's watchdog, the simulated
robots' odometry.

Tick ``n`` is due at ``t0 + n * period`` on a monotonic clock, so time spent in a tick does not accumulate as
drift. A tick that runs past the next deadline is an *overrun*: the next tick starts at once and the schedule
catches up. A loop more than one period behind (the process was descheduled, a tick blocked) does not run the
missed ticks in a burst; it counts them as *skipped* and restarts the schedule from now, since a burst of
commands computed from the same inputs would only load the network.

The clock and the wait are passed in (defaults ``time.monotonic`` and ``stop.wait``), so the schedule is
testable without sleeping; the default wait returns as soon as ``stop`` is set.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class LoopStats:
    """What a loop did: ticks run, ticks that ran past the next deadline, deadlines dropped to catch up."""

    ticks: int = 0
    overruns: int = 0
    skipped: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"ticks": self.ticks, "overruns": self.overruns, "skipped": self.skipped}


class Periodic:
    """A loop calling ``tick(n)`` at ``rate_hz`` (n = 0, 1, ... counts the ticks run) until stopped.

    :attr:`stats` may be read from another thread while the loop runs.
    """

    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.monotonic) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"rate_hz must be positive, not {rate_hz}")
        self.period_s = 1.0 / rate_hz
        self._clock = clock
        self._lock = threading.Lock()
        self._stats = LoopStats()

    @property
    def stats(self) -> LoopStats:
        with self._lock:
            return self._stats

    def run(
        self,
        tick: Callable[[int], object],
        stop: threading.Event,
        duration_s: float | None = None,
        wait: Callable[[float], object] | None = None,
    ) -> LoopStats:
        """Tick until ``stop`` is set or ``duration_s`` (s) has passed since the first tick; returns :attr:`stats`.

        ``wait(s)`` waits up to ``s`` seconds (default ``stop.wait``, which ``stop`` cuts short).
        """
        wait = stop.wait if wait is None else wait
        period, clock = self.period_s, self._clock
        t_next = clock()
        end = None if duration_s is None else t_next + duration_s
        n = overruns = skipped = 0
        while not stop.is_set() and (end is None or clock() < end):
            tick(n)
            n += 1
            t_next += period
            now = clock()
            if now > t_next:
                overruns += 1
                behind = now - t_next
                if behind > period:
                    skipped += int(behind // period)
                    t_next = now
            with self._lock:
                self._stats = LoopStats(n, overruns, skipped)
            if now < t_next:
                wait(t_next - now)
        return self.stats
