"""Each robot's agent and bridge in one process (``RunOptions.together``, ``fleet up --together``, ``triform robot``).

Real processes on a loopback router, as ``test_fleet.py``: the square's four robots, each robot's agent and bridge
sharing one Zenoh session in a ``robot-ROBOT`` process beside its guard, form what the single-process simulator
forms; a kill -9 of one robot process (agent and bridge at once) leaves its guard holding the robot at zero within
the bound of ``test_deaths.py``, and its restart forms the square again.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from agent.fleetfile import load_fleet
from simfleet.launch.fleet import FleetRun, RunOptions
from tests.simfleet.launch.test_deaths import NO_LIMIT, UP_S, Deaths
from tests.simfleet.launch.test_fleet import FORM_TIMEOUT_S, assert_same_formation_as_sim


@pytest.mark.multiprocess
@pytest.mark.timeout(300)
def test_a_square_with_each_robots_agent_and_bridge_on_one_session_forms_and_survives_a_kill_9_of_one(
    tmp_path: Path,
) -> None:
    fleet = load_fleet("exp1-square-line")
    robots = fleet.robot_names
    victim = "tb3_2"
    with FleetRun(fleet, tmp_path, RunOptions(together=True, restart=NO_LIMIT, record=False)) as run:
        assert set(run.procs.procs) == {"router", "simfleet", *(f"{p}-{r}" for p in ("robot", "guard") for r in robots)}
        assert run.host("agent", victim) == run.host("bridge", victim) == f"robot-{victim}"
        deaths = Deaths(run, random.Random(3))
        try:
            deaths.wait_moving([victim])
            # the bridge dies with the agent: its guard holds the robot (the bound counts the guard's takeover)
            deaths.measure("bridge", [victim], deaths.sigkill(f"robot-{victim}")[0])
            assert run.wait_until(deaths.all_up, UP_S)
        finally:
            deaths.close()
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    assert res.unreported == []
    sessions = {r: res.reports[f"agent-{r}"]["session"] for r in robots}
    assert all(res.reports[f"bridge-{r}"]["session"] == sessions[r] for r in robots)
    assert len(set(sessions.values())) == len(robots)  # each robot's pair on its own router: a session each
    assert res.reports[f"guard-{victim}"]["counters"]["zero_sent"] > 0
    assert run.procs.procs[f"robot-{victim}"].starts == 2


@pytest.mark.multiprocess
@pytest.mark.timeout(120)
def test_apart_a_robots_agent_and_bridge_have_sessions_of_their_own(tmp_path: Path) -> None:
    fleet = load_fleet("exp1-square-line")
    with FleetRun(fleet, tmp_path, RunOptions(record=False, guards=False)) as run:
        assert run.host("agent", "tb3_0") == "agent-tb3_0" and run.host("bridge", "tb3_0") == "bridge-tb3_0"
        res = run.finish()
    assert res.unreported == []
    for r in fleet.robot_names:
        assert res.reports[f"agent-{r}"]["session"] != res.reports[f"bridge-{r}"]["session"]
