"""``triform fleet shape`` against a running fleet of real processes (router, simulated robots, bridges, guards,
agents over Zenoh): the rectangle becomes the hexagon live (the paper's figure 7 as a transition), with no
collision and no law evaluation mixing versions; an agent restarted afterwards learns the version from the
router; a shape that fails validation is refused in one line before anything is sent."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agent import codec
from agent.metrics import min_pair_distance
from simfleet.launch.cli import fleet_from_scenario
from simfleet.launch.fleet import FleetRun
from simfleet.launch.processes import REPO_ROOT

SCENARIO = "fig7-rectangle-to-hexagon-live"
FORM_TIMEOUT_S = 90.0
EVALUATED = ("running", "near_stale", "infeasible", "invalid")
"""The states of a cycle in which the law was evaluated (every other is decided before it)."""


def triform(*args: str) -> list[str]:
    return [sys.executable, "-m", "triform", *args]


def rel_out_versions(bag: Path) -> dict[str, list[int]]:
    """Each robot's relative positions' versions, in the order the recorder took them."""
    from rosbags.highlevel import AnyReader

    out: dict[str, list[int]] = {}
    with AnyReader([bag], default_typestore=codec.typestore()) as r:
        conns = [c for c in r.connections if c.topic.endswith("/rel/out")]
        for c, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            out.setdefault(m.sender, []).append(int(m.version))
    return out


@pytest.mark.multiprocess
@pytest.mark.timeout(400)
def test_the_rectangle_becomes_the_hexagon_live_without_collision_or_mixed_versions(tmp_path: Path) -> None:
    fleet = fleet_from_scenario(SCENARIO)
    hexagon = fleet.shapes[0]
    clearance = min(fleet.clearance(a, b) for a in fleet.robot_names for b in fleet.robot_names if a != b)
    with FleetRun(fleet, tmp_path) as run:
        m = run.monitor
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)  # the rectangle holds
        report = tmp_path / "shape.json"
        cmd = triform("fleet", "shape", "hexagon", "--fleet", str(run.fleet_file), "--connect", run.router,
                      "--timeout", "60", "--report", str(report))  # fmt: skip
        log = (tmp_path / "shape.log").open("w")
        with subprocess.Popen(cmd, cwd=REPO_ROOT, env=os.environ, stdout=log, stderr=subprocess.STDOUT) as shaper:
            try:
                assert run.wait_until(lambda: shaper.poll() is not None, 120.0)
            finally:
                shaper.kill()
        assert shaper.returncode == 0, (tmp_path / "shape.log").read_text()
        took = json.loads(report.read_text())
        assert took["version"] == 1 and took["missing"] == [] and took["refused"] == []
        m.set_formation(hexagon)
        assert run.recorder is not None  # the bag's scene draws the hexagon from the operator's shape on
        assert run.wait_until(lambda: run.recorder is not None and run.recorder.scene_version() == 1, 30.0)
        assert run.wait_until(run.formed, FORM_TIMEOUT_S), m.last_error()  # the hexagon holds
        assert all(st.version == 1 for st in m.agent_status.values())
        # a restarted agent learns the current version from the router, not from its fleet file
        run.kill("agent-tb3_0")
        first = m.agent_status["tb3_0"].cycles
        run.restart("agent-tb3_0")
        assert run.wait_until(lambda: m.agent_status["tb3_0"].cycles < first, 60.0)  # its new life reports
        assert m.agent_status["tb3_0"].version == 1
        # the hexagon still holds, so wait for the new life's own law evaluations, not for the shape
        assert run.wait_until(lambda: m.agent_status["tb3_0"].state == codec.STATE_RUNNING, 60.0)
        assert run.wait_until(run.formed, FORM_TIMEOUT_S), m.last_error()
        res = run.finish()
    assert float(min_pair_distance(res.points).min()) >= clearance
    agents = {k.removeprefix("agent-"): r for k, r in res.reports.items() if k.startswith("agent-")}
    assert sorted(agents) == fleet.robot_names
    for robot, r in agents.items():
        c = r["counters"]
        assert r["version"] == 1 and c["shape_refused"] == 0 and c["malformed"] == 0
        # every law evaluation was counted under the one version all its inputs carried
        assert sum(c["evaluations"].values()) == sum(c["state_cycles"].get(s, 0) for s in EVALUATED)
        if robot == "tb3_0":  # its new life took the router's shape before its first cycle
            assert set(c["evaluations"]) == {"1"} and c["reshapes"] == 1
        else:
            assert c["evaluations"].get("0", 0) > 0 and c["evaluations"].get("1", 0) > 0 and c["reshapes"] == 1
    assert res.bag is not None
    versions = rel_out_versions(res.bag)
    for robot in fleet.robot_names:  # each switched once, and never back (the restarted one included)
        v = versions[robot]
        assert v[0] == 0 and v[-1] == 1 and v == sorted(v), robot


def test_a_shape_that_fails_validation_is_refused_in_one_line_before_anything_is_sent(tmp_path: Path) -> None:
    bad = tmp_path / "square.yaml"
    bad.write_text((REPO_ROOT / "configs" / "formations" / "square.yaml").read_text())
    fleet_file = tmp_path / "fleet.yaml"
    data = fleet_from_scenario(SCENARIO).as_data()
    fleet_file.write_text(json.dumps(data))
    for formation, line in (
        (str(bad), "robots: 6 robots for a formation of 4 agents"),
        ("hexagon-tuned", "is not one of the fleet's shapes"),
    ):
        res = subprocess.run(
            triform("fleet", "shape", formation, "--fleet", str(fleet_file), "--connect", "tcp/127.0.0.1:1"),
            cwd=REPO_ROOT, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:") and line in lines[0], res.stderr
        assert "refused, nothing sent" in lines[0]


@pytest.mark.slow
@pytest.mark.multiprocess
@pytest.mark.timeout(600)
def test_fleet_up_of_the_live_figure_7_reports_convergence_per_version(tmp_path: Path) -> None:
    from simfleet.launch.cli import fleet_up

    s = fleet_up(SCENARIO, tmp_path / "run", progress=False)
    assert s["outcome"] == "formed" and s["messages"]["complete"]
    v0, v1 = s["versions"]
    assert (v0["version"], v0["formation"], v0["converged"]) == (0, "rectangle", True)
    assert (v1["version"], v1["formation"], v1["converged"]) == (1, "hexagon", True)
    assert s["reshape"]["missing"] == [] and s["min_pair_distance"] >= s["clearance_m"]
    assert np.isfinite(v1["convergence_time_s"])
