"""The fixed-rate loop: ticks on a grid without drift, catching up after an overrun, dropping a backlog, stopping."""

from __future__ import annotations

import threading

import pytest

from agent.runner import LoopStats, Periodic


class FakeTime:
    """A clock that moves only when the loop waits or a tick says it worked (the schedule's logic alone)."""

    def __init__(self) -> None:
        self.now = 100.0

    def clock(self) -> float:
        return self.now

    def wait(self, s: float) -> None:
        assert s > 0.0
        self.now += s


def run(
    rate_hz: float, work_s: dict[int, float], ticks: int, default_work_s: float = 0.0
) -> tuple[list[float], LoopStats]:
    """Run ``ticks`` ticks, tick n taking ``work_s.get(n, default_work_s)``; the start time of each, and the stats."""
    ft, stop, starts = FakeTime(), threading.Event(), []

    def tick(n: int) -> None:
        starts.append(ft.now)
        ft.now += work_s.get(n, default_work_s)
        if n + 1 == ticks:
            stop.set()

    stats = Periodic(rate_hz, ft.clock).run(tick, stop, wait=ft.wait)
    return starts, stats


def test_ticks_stay_on_the_grid_whatever_each_tick_takes() -> None:
    starts, stats = run(20.0, {}, 200, default_work_s=0.03)
    assert starts == pytest.approx([100.0 + n / 20.0 for n in range(200)], abs=1e-9)
    assert stats == LoopStats(ticks=200, overruns=0, skipped=0)


def test_an_overrun_starts_the_next_tick_at_once_and_the_schedule_catches_up() -> None:
    starts, stats = run(10.0, {3: 0.15}, 8)  # tick 3 takes 1.5 periods
    assert starts[4] == pytest.approx(100.45)  # late, at once
    assert starts[5:] == pytest.approx([100.5, 100.6, 100.7])  # back on the original grid
    assert stats == LoopStats(ticks=8, overruns=1, skipped=0)


def test_a_loop_far_behind_skips_the_missed_ticks_instead_of_bursting_and_restarts_from_now() -> None:
    starts, stats = run(10.0, {2: 0.35}, 6)  # tick 2 takes 3.5 periods: deadlines 0.3, 0.4, 0.5 pass
    assert starts[3:] == pytest.approx([100.55, 100.65, 100.75])
    assert stats == LoopStats(ticks=6, overruns=1, skipped=2)


def test_duration_counts_from_the_first_tick() -> None:
    ft, stop = FakeTime(), threading.Event()
    ticks: list[int] = []
    stats = Periodic(8.0, ft.clock).run(ticks.append, stop, duration_s=1.0, wait=ft.wait)  # 1/8 s: exact in binary
    assert ticks == list(range(8)) and stats.ticks == 8


def test_setting_stop_cuts_the_wait_short() -> None:
    loop, stop, ticked = Periodic(0.01), threading.Event(), threading.Event()  # a 100 s period
    th = threading.Thread(target=loop.run, args=(lambda n: ticked.set(), stop))
    th.start()
    assert ticked.wait(30.0)
    stop.set()
    th.join(timeout=30.0)
    assert not th.is_alive()
    assert loop.stats.ticks == 1


def test_the_rate_must_be_positive() -> None:
    with pytest.raises(ValueError):
        Periodic(0.0)
