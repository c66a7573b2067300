"""A real ``triform agent`` on real Zenoh answers every control point it receives with a command at once."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agent import codec, keys
from agent.codec import ControlPoint, ControlVelocity, RelativePosition
from agent.fleetfile import load_fleet
from agent.node import LocalView
from simfleet.launch.processes import REPO_ROOT, child_env
from tests.loopback import client, must_happen, router_session

POINTS = 40


@pytest.mark.multiprocess
def test_an_agent_process_sends_one_command_per_control_point_it_receives(tmp_path: Path) -> None:
    fleet = load_fleet("exp1-square-line")
    view = LocalView.from_fleet(fleet, "tb3_0")
    starts = {r.name: r.start for r in fleet.spec.robots}
    report = tmp_path / "agent.json"
    with router_session() as ep, client(ep, "bridge and neighbours") as w:
        got: list[ControlVelocity] = []
        w.subscribe(keys.command("square", "tb3_0"), lambda rx: got.append(codec.decode(rx.payload, ControlVelocity)))
        pose = w.publisher(keys.pose("square", "tb3_0"))
        nbrs = {n: w.publisher(keys.neighbour_source("square", "tb3_0", n, view.emulated)) for n in view.neighbours}
        args = ["agent", "--fleet", "exp1-square-line", "--robot", "tb3_0", "--connect", ep, "--report", str(report)]
        log = tmp_path / "agent.log"
        with log.open("wb") as out:
            proc = subprocess.Popen(
                [sys.executable, "-m", "triform", *args], cwd=REPO_ROOT, env=child_env(), stdout=out, stderr=out
            )
            try:
                ready = [pose, *nbrs.values()]
                must_happen(lambda: bool(got) and all(p.matching() for p in ready), 60.0, what="the agent's routes")
                for seq in range(1, POINTS + 1):
                    for n, pub in nbrs.items():
                        pub.put(codec.encode(RelativePosition(n, "fleet", time.time_ns(), seq, *starts[n][:2])))
                    pose.put(codec.encode(ControlPoint("tb3_0", "fleet", time.time_ns(), seq, 0.05, 0.0, 0.0)))
                    must_happen(lambda s=seq: any(c.pose_seq == s for c in got), 20.0, what=f"a command for {seq}")
                proc.send_signal(signal.SIGTERM)
                assert proc.wait(timeout=30) == 0, log.read_text()
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    rep = json.loads(report.read_text())
    assert rep["mode"] == "arrival"
    assert rep["received"][keys.pose("square", "tb3_0")] == POINTS
    assert rep["commands"]["on_arrival"] == POINTS and rep["commands"]["superseded"] == 0
    assert rep["times_ns"]["pose_seq"] == list(range(1, POINTS + 1))  # each answered by a command of its own
    assert rep["counters"]["cycles"] == rep["commands"]["on_arrival"] + rep["commands"]["on_tick"]
    assert {c.pose_seq for c in got} >= set(range(1, POINTS + 1))
