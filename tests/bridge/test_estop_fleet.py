"""The operator's stop on a running fleet of real processes (``FleetRun``: router, simulated robots each behind a
router of its own, a bridge, a guard and an agent per robot), through the ``triform fleet`` commands.

Each robot's cmd_vel and its bridge's status are heard on the robot's own router, where the simulated robot hears
them (and still there while the fleet's router is down).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from agent import codec, keys
from agent.codec import BridgeStatus
from agent.fleetfile import load_fleet
from agent.transport import Received, Transport
from simfleet.launch.fleet import FleetRun, RestartPolicy, RunOptions
from simfleet.launch.processes import REPO_ROOT, child_env, wait_port
from tests.loopback import client, must_happen

pytestmark = [pytest.mark.multiprocess]

UP_S = 180.0


@dataclass
class Tap:
    """One robot's cmd_vel (receipt order) and its bridge's last status, heard on the robot's own router."""

    robot: str
    cmd_vel_type: codec.CmdVelType
    moving: list[bool] = field(default_factory=list)
    status: BridgeStatus | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_cmd_vel(self, rx: Received) -> None:
        c = codec.decode_cmd_vel(rx.payload, self.cmd_vel_type)
        with self.lock:
            self.moving.append((c.linear_x, c.angular_z) != (0.0, 0.0))

    def on_status(self, rx: Received) -> None:
        st = codec.decode(rx.payload, BridgeStatus)
        with self.lock:
            self.status = st

    def count(self) -> int:
        with self.lock:
            return len(self.moving)

    def since(self, k: int) -> list[bool]:
        with self.lock:
            return self.moving[k:]

    def state(self) -> str | None:
        with self.lock:
            return None if self.status is None else codec.BRIDGE_STATES[self.status.state]


def triform(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**child_env(), "COLUMNS": "250"}
    env.pop("TRIFORM_EXIT_WITH_PARENT", None)
    return subprocess.run(
        [sys.executable, "-m", "triform", *args], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=120
    )


class Taps:
    def __init__(self, run: FleetRun) -> None:
        self.run = run
        self.taps = {r: Tap(r, run.fleet.robot(r).cmd_vel) for r in run.fleet.robot_names}
        self.sessions: list[Transport] = []
        for r, tap in self.taps.items():
            t = client(run.robot_routers[r], f"tap {r}").__enter__()
            self.sessions.append(t)
            t.subscribe(keys.cmd_vel(r), tap.on_cmd_vel)
            t.subscribe(keys.bridge_status(run.fleet.name, r), tap.on_status)

    def close(self) -> None:
        for t in self.sessions:
            t.close()

    def marks(self) -> dict[str, int]:
        return {r: t.count() for r, t in self.taps.items()}

    def wait(self, cond: object, what: str, timeout: float = 60.0) -> None:
        assert callable(cond)
        assert self.run.wait_until(cond, timeout), what

    def all_move_since(self, marks: dict[str, int]) -> bool:
        return all(any(t.since(marks[r])) for r, t in self.taps.items())

    def still_after(self, marks: dict[str, int], robots: list[str] | None = None, n: int = 20) -> None:
        """``n`` more cmd_vel samples of each robot (of ``robots``), every one of them zero."""
        names = robots or list(self.taps)

        def enough() -> bool:
            for r in names:
                assert not any(self.taps[r].since(marks[r])), f"{r} was sent a moving cmd_vel while stopped"
            return all(len(self.taps[r].since(marks[r])) >= n for r in names)

        self.wait(enough, f"{n} zero cmd_vel samples at {names}")


def test_stop_latches_through_restarts_until_resume_and_losing_the_stop_channel_stops(tmp_path: Path) -> None:
    fleet = load_fleet("exp1-square-line")
    with FleetRun(fleet, tmp_path, RunOptions(record=False, restart=RestartPolicy())) as run:
        taps = Taps(run)
        try:
            fleet_file = str(run.fleet_file)
            names = run.fleet.robot_names
            taps.wait(lambda: taps.all_move_since(dict.fromkeys(names, 0)), "every robot driven", UP_S)

            out = triform("fleet", "stop", "--fleet", fleet_file)
            assert out.returncode == 0, out.stdout + out.stderr
            assert f"every robot ({len(names)}) acknowledged the stop" in out.stdout
            for r in names:
                assert f"{r}: stop acknowledged (bridge stopped)" in out.stdout
            marks = taps.marks()  # after every acknowledgement: nothing moving from here on
            taps.still_after(marks)
            assert all(t.state() == "stopped" and t.status is not None and t.status.latched for t in taps.taps.values())

            status = triform("fleet", "status", "--fleet", fleet_file, "--once", "--wait", "30")
            assert status.returncode == 0, status.stdout + status.stderr
            assert status.stdout.count("stopped (latched)") == len(names), status.stdout

            # a bridge killed outright and started again, and an agent likewise: still stopped
            run.kill("bridge-tb3_0")
            stop_again = triform("fleet", "stop", "--fleet", fleet_file, "--timeout", "2")
            assert stop_again.returncode == 1 and "not acknowledged within 2 s: tb3_0" in stop_again.stdout
            run.restart("bridge-tb3_0")
            run.kill("agent-tb3_1")
            run.restart("agent-tb3_1")
            taps.wait(lambda: run.monitor.alive_count("/alive/bridge") == len(names), "the bridge back", UP_S)
            taps.wait(lambda: run.monitor.alive_count("/alive/agent") == len(names), "the agent back", UP_S)
            marks = taps.marks()
            taps.still_after(marks, n=40)
            assert taps.taps["tb3_0"].state() == "stopped"

            out = triform("fleet", "resume", "--fleet", fleet_file)
            assert out.returncode == 0, out.stdout + out.stderr
            assert f"every robot ({len(names)}) acknowledged the resume" in out.stdout
            marks = taps.marks()
            taps.wait(lambda: taps.all_move_since(marks), "every robot moving again after the resume")

            # the fleet's router (the stop channel's holder) gone: every bridge holds its robot and says why
            run.kill("router")
            must_happen(
                lambda: all(t.state() == "no_stop_channel" for t in taps.taps.values()),
                what="every bridge reporting no stop channel",
            )
            marks = taps.marks()
            taps.still_after(marks)
            run.restart("router")
            host, port = run.router.split("/", 1)[1].rsplit(":", 1)
            assert wait_port(host, int(port), 30.0)
            marks = taps.marks()
            taps.wait(lambda: taps.all_move_since(marks), "every robot moving again with the router back", UP_S)
        finally:
            taps.close()
    state = tmp_path / "state"
    assert sorted(p.name for p in state.iterdir()) == [f"estop-{fleet.name}-{r}.json" for r in fleet.robot_names]
    assert os.path.getsize(state / f"estop-{fleet.name}-tb3_0.json") > 0
