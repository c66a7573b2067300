"""The link interface: backend lookup and thread-safe counters (pure logic)."""

from __future__ import annotations

import threading

import pytest

from agent.defaults import ROBOT_MODELS
from bridge.errors import LinkError
from bridge.link import LinkSettings, LinkStats, open_link

V_MAX, W_MAX = ROBOT_MODELS["waffle_pi"].v_max, ROBOT_MODELS["waffle_pi"].w_max


def test_unknown_backend_is_a_link_error_naming_robot_and_backend() -> None:
    with pytest.raises(LinkError, match=r"tb3_0: unknown backend 'carrier-pigeon'"):
        open_link("carrier-pigeon", LinkSettings(robot="tb3_0", v_max=V_MAX, w_max=W_MAX))


def test_stats_count_across_threads() -> None:
    stats = LinkStats()

    def work() -> None:
        for _ in range(1000):
            stats.add(odom_received=1, cmd_sent=2)

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert stats.snapshot() == {
        "cmd_sent": 8000,
        "cmd_nonfinite": 0,
        "cmd_clamped": 0,
        "cmd_after_close": 0,
        "odom_received": 4000,
        "odom_malformed": 0,
        "odom_unhandled": 0,
    }
