"""Bad clocks against a whole fleet of processes over a real router on loopback.

Robots whose clocks are minutes off (``TRIFORM_CLOCK_OFFSET_S``) form the fleet as they do without, and no
message is refused for its stamp. Forged messages (a 2038 stamp, 1e308, a fake neighbour 1 km away at 20 Hz, and
every other kind of issue 10) are put on every key in one run:
``tests/simfleet/launch/test_fleet.py::test_hostile_payloads_on_every_key_agents_and_bridges_subscribe_to_change_nothing``.
"""

from __future__ import annotations

from typing import Any

import pytest

from agent.clock import CLOCK_OFFSET_ENV
from agent.fleetfile import load_fleet
from simfleet.launch.fleet import FleetRun
from tests.simfleet.launch.test_fleet import FORM_TIMEOUT_S, assert_same_formation_as_sim

pytestmark = [pytest.mark.multiprocess, pytest.mark.timeout(300)]


def test_robots_10_minutes_ahead_and_behind_form_the_fleet(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """tb3_0's computer runs 10 min ahead, tb3_2's 10 min behind (agent and bridge alike); the robots' own
    odometry stamps stay on the true clock, so each bridge also sees its robot 10 minutes off."""
    monkeypatch.setenv(CLOCK_OFFSET_ENV, "tb3_0=600,tb3_2=-600")
    fleet = load_fleet("exp1-square-line")
    with FleetRun(fleet, tmp_path) as run:
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    skew = {"tb3_0": 600.0, "tb3_1": 0.0, "tb3_2": -600.0, "tb3_3": 0.0}
    for r in fleet.robot_names:
        agent, bridge = res.reports[f"agent-{r}"], res.reports[f"bridge-{r}"]
        for peer, c in agent["peers"].items():
            assert c["offset_s"] == pytest.approx(skew[r] - skew[peer], abs=0.5), (r, peer)
            assert c["stamp_out_of_window"] == c["out_of_order"] == c["clock_jumps"] == 0, (r, peer, c)
        assert bridge["odometry"]["offset_s"] == pytest.approx(skew[r], abs=0.5)
        assert bridge["commands"]["offset_s"] == pytest.approx(0.0, abs=0.5)
        assert bridge["commands"]["stamp_out_of_window"] == bridge["odometry"]["stamp_out_of_window"] == 0
