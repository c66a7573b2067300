"""``triform fleet move`` against a running fleet of real processes: the formation follows the leader and keeps
its shape; bad moves are refused in one line before anything is sent."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agent.fleetfile import load_fleet
from agent.kinematics import control_point
from simfleet.launch.fleet import FleetRun
from simfleet.launch.processes import REPO_ROOT

FORM_TIMEOUT_S = 90.0


def triform(*args: str) -> list[str]:
    return [sys.executable, "-m", "triform", *args]


@pytest.mark.multiprocess
@pytest.mark.timeout(300)
def test_a_formed_square_follows_the_leader_and_keeps_its_shape(tmp_path: Path) -> None:
    fleet = load_fleet("exp1-square-line")
    with FleetRun(fleet, tmp_path) as run:
        m = run.monitor
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        L = run.fleet.spec.control.L
        before = m.current_pose()
        assert before is not None
        k0 = len(m.errors)
        cmd = triform("fleet", "move", "--fleet", str(run.fleet_file), "--connect", run.router, "--by", "0.3", "0.1",
                      "--speed", "0.05", "--no-progress", "--report", str(tmp_path / "move.json"))  # fmt: skip
        log = (tmp_path / "move.log").open("w")
        with subprocess.Popen(cmd, cwd=REPO_ROOT, env=os.environ, stdout=log, stderr=subprocess.STDOUT) as mover:
            try:
                assert run.wait_until(lambda: mover.poll() is not None, 60.0)
            finally:
                mover.kill()
        assert mover.returncode == 0, (tmp_path / "move.log").read_text()
        led = json.loads((tmp_path / "move.json").read_text())
        np.testing.assert_allclose(np.subtract(led["goal"], led["origin"]), [0.3, 0.1], atol=1e-9)
        assert led["miss_m"] is not None and led["miss_m"] <= 0.01 and led["dropped"] == 0

        def centroid() -> np.ndarray:
            now = m.current_pose()
            assert now is not None
            out: np.ndarray = control_point(now, L).mean(axis=0)
            return out

        # the robots' own odometry agrees: the formation is where the leader led it
        assert np.hypot(*(control_point(before, L).mean(axis=0) - led["origin"])) < 0.05
        assert run.wait_until(lambda: float(np.hypot(*(centroid() - led["goal"]))) < 0.02, 20.0), centroid()
        during = np.array(m.errors[k0:])
        assert during.size > 0 and float(during.max()) < m.tolerance, float(during.max())
        assert "ended with zero" in (tmp_path / "move.log").read_text(), (tmp_path / "move.log").read_text()
        statuses = list(m.agent_status.values())
        assert len(statuses) == 4 and all(s.malformed == 0 for s in statuses)


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["--by", "0.3", "0", "--speed", "0.5"], "speed: 0.5 m/s is not below the slowest robot's"),
        (["--speed", "0.05"], "give either --by DX DY or --path FILE"),
        (["--by", "0", "0"], "--by: 0 0 m is not a finite, non-zero move"),
        (["--path", "PATHFILE"], "path[1][0]: Input should be less than or equal to"),
    ],
)
def test_a_bad_move_is_refused_in_one_line_before_anything_is_sent(tmp_path: Path, args: list[str], line: str) -> None:
    path = tmp_path / "path.yaml"
    path.write_text("path: [[0, 0], [1e12, 0]]\n")
    args = [str(path) if a == "PATHFILE" else a for a in args]
    res = subprocess.run(
        triform("fleet", "move", "--fleet", "exp1-square-line", "--connect", "tcp/127.0.0.1:1", *args),
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and line in lines[0], res.stderr


@pytest.mark.slow
@pytest.mark.multiprocess
@pytest.mark.timeout(600)
def test_fleet_up_of_the_moving_square_keeps_its_shape_along_the_3_m_path(tmp_path: Path) -> None:
    from simfleet.launch.cli import fleet_up

    s = fleet_up("move-square-path", tmp_path / "run", progress=False)
    assert s["outcome"] == "formed" and s["messages"]["complete"]
    assert s["move_path_m"] == pytest.approx(3.0)
    assert s["move_max_shape_error_m"] is not None and s["move_max_shape_error_m"] < s["shape_tolerance_m"]
    assert s["leader"]["miss_m"] is not None and s["leader"]["miss_m"] <= 0.01
