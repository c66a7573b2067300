"""``triform robot``: a robot's agent and bridge in one process, on one session (the fleet test is
``tests/simfleet/launch/test_together.py``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from agent.cli_options import Hosted
from agent.fleetfile import build_fleet, load_fleet
from agent.runtime_cli import agent_specs
from bridge.cli import bridge_specs, loop_timeout_s, robot_session
from simfleet.launch.processes import REPO_ROOT, child_env


def test_a_robots_agent_and_bridge_share_a_session_and_only_ros2dds_bridges_share_it_with_other_robots() -> None:
    base = load_fleet("exp1-square-line")
    data = base.as_data()
    data["robots"][1]["backend"] = "dds"
    fleet = build_fleet(data, base.source)
    a, b = (Hosted(r, ["tcp/127.0.0.1:7447"], None) for r in ("tb3_0", "tb3_1"))
    assert fleet.robot("tb3_0").backend == "ros2dds"
    assert robot_session(fleet, a) == "tcp/127.0.0.1:7447"
    assert robot_session(fleet, b) == "tcp/127.0.0.1:7447 (tb3_1)"

    def share(h: Hosted) -> str:
        return robot_session(fleet, h)

    nodes = bridge_specs(fleet, [a, b], share=share) + agent_specs(fleet, [a, b], share=share)
    assert [(n.name, n.share) for n in nodes] == [
        ("bridge tb3_0", "tcp/127.0.0.1:7447"),
        ("bridge tb3_1", "tcp/127.0.0.1:7447 (tb3_1)"),
        ("agent tb3_0", "tcp/127.0.0.1:7447"),
        ("agent tb3_1", "tcp/127.0.0.1:7447 (tb3_1)"),
    ]
    # apart, the dds bridge keeps a session of its own and the agents share theirs
    assert [n.share for n in bridge_specs(fleet, [a, b])] == ["tcp/127.0.0.1:7447", None]


def test_triform_robot_refuses_a_robot_named_twice_in_one_line(tmp_path: Path) -> None:
    twice = ["--robot", "tb3_0", "--robot", "tb3_0"]
    args = ["robot", "--fleet", "exp1-square-line", *twice, "--report-dir", str(tmp_path)]
    res = subprocess.run(
        [sys.executable, "-m", "triform", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=REPO_ROOT,
        env=child_env(),
    )
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == ["error: triform robot: --robot: tb3_0 given more than once"]


@pytest.mark.parametrize(
    ("timeouts", "rates", "expected"),
    [
        ({}, {}, 0.1),
        ({"loop_s": 0.25}, {}, 0.25),
        ({"loop_s": None}, {"agent_mode": "timer"}, None),
        ({"loop_s": 0.1}, {"agent_mode": "timer", "agent_hz": 40.0}, 0.125),
    ],
)
def test_the_bridges_loop_bound_is_the_fleets_plus_a_timer_agents_period(
    timeouts: dict[str, Any], rates: dict[str, Any], expected: float | None
) -> None:
    fleet = build_fleet(
        {
            "name": "sq",
            "formation": "square",
            "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]} for i in range(4)],
            "timeouts": timeouts,
            "rates": rates,
        },
        "t",
    )
    assert loop_timeout_s(fleet.spec) == (None if expected is None else pytest.approx(expected))
