"""Several robots per agent, bridge and guard process (``RunOptions.pack``, ``fleet up --pack``).

The fleet test is real processes on a loopback router, as ``test_fleet.py``: the square's four robots, two per
process, form what the single-process simulator forms; a kill -9 of one agent process stops its two robots (their
bridges' watchdog) and, through them, their neighbours, and its restart forms the square again.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from agent import codec
from agent.fleetfile import load_fleet
from simfleet.errors import FleetError
from simfleet.launch.cli import check_fleet_fits, choose_pack, choose_placement
from simfleet.launch.fleet import FleetRun, RunOptions
from tests.simfleet.launch.test_fleet import FORM_TIMEOUT_S, assert_same_formation_as_sim, moving, still


def test_up_to_24_robots_run_a_process_each_where_the_cores_carry_it_and_larger_fleets_are_packed() -> None:
    assert choose_pack(4, True, available_mb=500.0, cores=2) == 1
    assert choose_pack(6, True, cores=2) == 1  # 18 processes on 2 cores: at most 10 per core
    assert choose_pack(7, True, cores=2) == 4  # 21 would be more: one agent, bridge and guard process per core
    assert choose_pack(10, True, cores=2) == 5
    assert choose_pack(24, True, available_mb=64_000.0, cores=8) == 1
    assert choose_pack(24, True, available_mb=64_000.0, cores=4) == 6
    assert choose_pack(48, True, available_mb=64_000.0) == 6  # 8 processes per role
    assert choose_pack(100, True, available_mb=64_000.0) == 13
    assert choose_pack(100, True, available_mb=2_500.0) == 34  # 3 per role: 11 processes, 2.2 GB
    check_fleet_fits(100, True, available_mb=4_000.0, pack=13, cores=4)
    with pytest.raises(FleetError, match=r"100 robots need 26 processes of about 120 MB each \(13 robots per"):
        check_fleet_fits(100, True, available_mb=3_000.0, pack=13)


@pytest.mark.multiprocess
@pytest.mark.timeout(300)
def test_fleet_up_runs_agent_and_bridge_together_where_it_packs_a_small_fleet_onto_the_cores() -> None:
    assert choose_placement(10, True, cores=2) == (5, True)
    assert choose_placement(6, True, cores=2) == (1, False)
    assert choose_placement(10, True, together=False, cores=2) == (5, False)
    assert choose_placement(10, True, pack=5, cores=2) == (5, False)  # a pack asked for: apart unless asked
    assert choose_placement(4, True, pack=1, together=True, cores=2) == (1, True)
    assert choose_placement(48, True, cores=2)[1] is False  # large fleets: packed to 8 per role, apart as measured


def test_a_packed_square_forms_like_the_simulator_and_a_kill_9_of_an_agent_process_stops_its_robots(
    tmp_path: Path,
) -> None:
    fleet = load_fleet("exp1-square-line")
    robots = fleet.robot_names
    with FleetRun(fleet, tmp_path, RunOptions(pack=2)) as run:
        hosts = {f"{role}s-{k}" for role in ("agent", "bridge", "guard") for k in (0, 1)}
        assert set(run.procs.procs) == {"router", "simfleet", *hosts}
        assert run.host("agent", "tb3_1") == "agents-0" and run.host("guard", "tb3_2") == "guards-1"
        assert run.wait_until(lambda: moving(run), FORM_TIMEOUT_S)
        run.kill("agents-0")
        victims = ["tb3_0", "tb3_1"]
        m = run.monitor

        def stopped() -> bool:
            bridges = [m.bridge_status.get(r) for r in victims]
            return all(b is not None and b.state == codec.BRIDGE_AGENT_STALE for b in bridges)

        assert run.wait_until(stopped, 20.0)
        # the square's other two each have a victim for a neighbour: the whole fleet halts
        assert run.wait_until(lambda: all(m.twist.get(r) == (0.0, 0.0) for r in robots), 20.0)
        assert still(run, robots) < 0.002
        run.restart("agents-0")
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    assert res.unreported == []
    for role in ("agent", "bridge", "guard"):
        for r in robots:
            assert res.reports[f"{role}-{r}"]["robot"] == r
    assert all(res.reports[f"bridge-{r}"]["counters"]["zero_sent"] > 0 for r in victims)
    assert run.procs.procs["agents-0"].starts == 2 and run.procs.procs["agents-1"].starts == 1
