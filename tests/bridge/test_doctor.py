"""``triform doctor`` against TurtleBot3 stand-ins on DDS and a real router: each fault named in plain words."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from bridge.ddsconfig import unused_domain_id, use_loopback

use_loopback()
pytest.importorskip("cyclonedds")

from agent import keys  # noqa: E402
from agent.fleetfile import Fleet, load_fleet  # noqa: E402
from agent.transport import Transport  # noqa: E402
from agent.zconfig import node_config  # noqa: E402
from bridge.doctor import RobotReport, examine, odometry_findings, router_reachable  # noqa: E402
from simfleet.standins.cli import stand_in_specs  # noqa: E402
from simfleet.standins.dds import DdsFleet  # noqa: E402
from tests.loopback import free_port, must_happen, zenoh_session  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def fleet_file(tmp_path: Path, domain: int, router: str) -> Path:
    base = load_fleet("exp1-square-line")
    data = base.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = base.formation.to_spec()
    for r in data["robots"]:
        r.update(backend="dds", ros_domain_id=domain, cmd_vel="TwistStamped")
    data["zenoh"]["router"] = [router]
    data["network"]["emulated"] = False
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[Fleet, Path, Any]]:
    """A router, and four stand-ins: tb3_0 healthy, tb3_1 with a clock 3 s ahead, tb3_2 silent, tb3_3 on Humble."""
    domain = unused_domain_id()
    router = f"tcp/127.0.0.1:{free_port()}"
    path = fleet_file(tmp_path, domain, router)
    fleet = load_fleet(str(path))
    specs = stand_in_specs(fleet)
    specs[1] = dataclasses.replace(specs[1], clock_offset_s=3.0)
    specs[3] = dataclasses.replace(specs[3], cmd_vel_type="Twist")
    with zenoh_session("router", listen=[router]), DdsFleet(specs) as robots:
        robots["tb3_2"].mute_odometry()
        with Transport(node_config(fleet.spec.zenoh), "a bridge") as bridge:
            bridge.token(keys.bridge_alive(fleet.name, "tb3_0"))
            yield fleet, path, robots


def test_each_robot_is_diagnosed(lab: tuple[Fleet, Path, Any]) -> None:
    fleet, _, _ = lab
    with Transport(node_config(fleet.spec.zenoh), "doctor") as t:
        reports = {r.robot: r for r in examine(fleet, t, duration_s=2.0)}
    ok = reports["tb3_0"]
    assert ok.ok, ok.problems
    assert ok.bridge_alive and not ok.agent_alive and ok.notes  # no agent: a note, not a fault
    assert ok.odom_rate_hz is not None and 10.0 < ok.odom_rate_hz < 30.0
    assert ok.clock_skew_s is not None and abs(ok.clock_skew_s) < 0.5
    assert any("rt/tb3_0/cmd_vel subscribed as geometry_msgs::msg::dds_::TwistStamped_" in s for s in ok.ros_side)
    skewed = reports["tb3_1"]
    assert skewed.clock_skew_s is not None and -3.5 < skewed.clock_skew_s < -2.5
    assert any("clock is 3.0" in p and "ahead of this machine's" in p and "NTP" in p for p in skewed.problems)
    silent = reports["tb3_2"]
    assert silent.odom_samples == 0 and any("no odometry arrived in 2 s" in p for p in silent.problems)
    assert any("publishes rt/tb3_2/odom but sends nothing" in p for p in silent.problems)
    humble = reports["tb3_3"]
    assert any("subscribes cmd_vel as Twist but the fleet file says TwistStamped" in p for p in humble.problems)
    for name in ("tb3_1", "tb3_2", "tb3_3"):
        assert any(f"no triform bridge for {name} is connected" in p for p in reports[name].problems)


def test_the_command_prints_the_verdicts_and_fails(lab: tuple[Fleet, Path, Any]) -> None:
    _, path, _ = lab
    out = subprocess.run(
        [sys.executable, "-m", "triform", "doctor", "--fleet", str(path), "--duration", "2", "--robot", "tb3_0",
         "--robot", "tb3_3"],
        cwd=REPO, env={**os.environ, "COLUMNS": "200"}, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 1, out.stderr
    assert "tb3_3: the robot subscribes cmd_vel as Twist but the fleet file says TwistStamped" in out.stdout
    assert "tb3_1" not in out.stdout


def test_an_unreachable_router_is_said_so(tmp_path: Path) -> None:
    dead = f"tcp/127.0.0.1:{free_port()}"
    assert router_reachable(dead) is not None
    path = fleet_file(tmp_path, unused_domain_id(), dead)
    out = subprocess.run(
        [sys.executable, "-m", "triform", "doctor", "--fleet", str(path), "--duration", "0.5"],
        cwd=REPO, env={**os.environ, "COLUMNS": "200"}, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 1
    assert "the fleet's router does not answer" in out.stdout and "triform router --fleet FLEET" in out.stdout


def test_odometry_findings_in_plain_words() -> None:
    slow = RobotReport("tb3_0", "dds")
    odometry_findings(slow, [(int(i * 0.25e9), int(i * 0.25e9)) for i in range(8)], 2.0)
    assert slow.odom_rate_hz == pytest.approx(4.0)
    assert any("4.0 Hz" in p and "about 20 Hz" in p for p in slow.problems)
    behind = RobotReport("tb3_0", "dds")
    odometry_findings(behind, [(int(i * 5e7) + int(2e9), int(i * 5e7)) for i in range(40)], 2.0)
    assert any("2.00 s behind this machine's" in p for p in behind.problems)


def test_ros2dds_robots_odometry_on_the_zenoh_keys(tmp_path: Path) -> None:
    import threading
    import time

    from agent import codec

    router = f"tcp/127.0.0.1:{free_port()}"
    base = load_fleet("exp1-square-line")
    data = base.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = base.formation.to_spec()
    data["zenoh"]["router"] = [router]
    fleet_path = tmp_path / "ros2dds.yaml"
    fleet_path.write_text(yaml.safe_dump(data, sort_keys=False))
    fleet = load_fleet(str(fleet_path))
    stop = threading.Event()
    with zenoh_session("router", listen=[router]), zenoh_session("client", connect=[router]) as robot:

        def tb3_0_at_20_hz() -> None:
            while not stop.wait(0.05):
                o = codec.Odometry2D(0.0, 0.0, 0.0, 0.0, 0.0, time.time_ns(), "tb3_0/odom", "tb3_0/base_footprint")
                robot.put("tb3_0/odom", codec.encode_odometry(o))

        th = threading.Thread(target=tb3_0_at_20_hz, daemon=True)
        th.start()
        try:
            with Transport(node_config(fleet.spec.zenoh), "doctor") as t:
                reports = {r.robot: r for r in examine(fleet, t, duration_s=2.0, robots=["tb3_0", "tb3_1"])}
        finally:
            stop.set()
            th.join()
    assert reports["tb3_0"].odom_rate_hz is not None and 10.0 < reports["tb3_0"].odom_rate_hz < 30.0
    assert [p for p in reports["tb3_0"].problems if "bridge" not in p] == []
    assert any("nothing arrives on the Zenoh key tb3_1/odom: is zenoh-bridge-ros2dds running" in p
               for p in reports["tb3_1"].problems)  # fmt: skip


def test_the_offsets_and_refusals_of_agent_and_bridge_are_shown() -> None:
    from agent import codec
    from agent.codec import AgentStatus, BridgeStatus
    from bridge.doctor import status_findings, summary_line

    agent = AgentStatus(
        "tb3_0", 1, codec.STATE_RUNNING, (), 100, 0, 300, 0, 0, 310, stamp_refused=2, out_of_bounds=40,
        offset_peers=("tb3_0", "tb3_1"), offset_s=(0.002, -600.0),
    )  # fmt: skip
    bridge = BridgeStatus(
        "tb3_0", 1, codec.BRIDGE_DRIVING, 100, 0, 100, 0, 100, 0, 100, 0.001, 0.002, commands_stamp_refused=1,
        agent_offset_s=0.001, robot_offset_s=0.004,
    )  # fmt: skip
    r = RobotReport("tb3_0", "ros2dds")
    status_findings(r, agent, bridge)
    assert r.offsets_s == {
        "agent: its bridge": 0.002, "agent: tb3_1": -600.0, "bridge: its agent": 0.001, "bridge: odometry": 0.004,
    }  # fmt: skip
    assert r.refused == {
        "agent: stamped ahead of the window": 2,
        "agent: out of bounds": 40,
        "bridge: commands stamped ahead of the window": 1,
    }
    assert any("agent: tb3_1 -600.000 s" in n for n in r.notes)
    assert any("more than 0.5 s apart (agent: tb3_1)" in n and "NTP" in n for n in r.notes)
    assert r.ok and "refused 43" in summary_line(r)


def test_a_bridge_refusing_a_robot_of_another_cmd_vel_type_says_so_and_the_robot_gets_nothing(
    lab: tuple[Fleet, Path, Any], caplog: pytest.LogCaptureFixture
) -> None:
    """tb3_3 reads Twist, the fleet file says TwistStamped: its bridge sends nothing; it and the doctor say why."""
    import threading

    from agent import codec
    from bridge.cli import BridgeNode

    fleet, _, robots = lab
    stop = threading.Event()
    with Transport(node_config(fleet.spec.zenoh), "bridge tb3_3") as t:
        node = BridgeNode(fleet, "tb3_3", t)
        runner = threading.Thread(target=node.run, args=(stop,))
        runner.start()
        try:
            must_happen(lambda: node.core.state == codec.BRIDGE_CMD_VEL_REFUSED, what="the bridge refusing")
            refusals = [r.getMessage() for r in caplog.records if "refusing to drive" in r.getMessage()]
            with Transport(node_config(fleet.spec.zenoh), "doctor") as d:
                (report,) = examine(fleet, d, duration_s=1.0, robots=["tb3_3"])
        finally:
            stop.set()
            runner.join(timeout=10)
            node.close()
    assert report.bridge_state == "cmd_vel_refused"
    assert any("the bridge of tb3_3 refuses to drive" in p for p in report.problems)
    assert node.link.stats.cmd_refused > 0 and node.link.stats.cmd_sent == 0
    assert robots["tb3_3"].commands.received == 0
    assert refusals == [
        "tb3_3: refusing to drive: the robot subscribes cmd_vel as Twist but the fleet file says TwistStamped "
        "(set cmd_vel: Twist or auto)"
    ]
