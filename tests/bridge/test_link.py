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
        "cmd_refused": 0,
        "odom_wrong_frame": 0,
        "pose_received": 0,
        "pose_malformed": 0,
        "pose_wrong_frame": 0,
    }


def test_cmd_vel_auto_in_the_fleet_file_is_the_links_and_other_backends_refuse_it() -> None:
    import dataclasses

    from agent.fleetfile import build_fleet
    from bridge.link import fleet_link_settings
    from bridge.ros2dds import Ros2DdsLink

    robots = [{"name": f"tb3_{i}", "start": [i, 0, 0], "backend": "dds", "cmd_vel": "auto"} for i in range(4)]
    fleet = build_fleet({"name": "sq", "formation": "square", "robots": robots}, "t")
    settings = fleet_link_settings(fleet, "tb3_0", None)
    assert settings.cmd_vel_auto and fleet.robot("tb3_0").cmd_vel_guess == "TwistStamped"
    with pytest.raises(LinkError, match="tb3_0: cmd_vel: auto is not supported by the ros2dds backend yet"):
        Ros2DdsLink(dataclasses.replace(settings, session=object()))
