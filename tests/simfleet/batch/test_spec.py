"""The batch spec with robot bodies: their clearance, how far apart they start, and shapes they cannot hold."""

from __future__ import annotations

import pytest

from agent.errors import ConfigError
from agent.safetyspec import SafetySpec
from simfleet.batch.spec import START_GAP_M, BatchSpec
from simfleet.experiments.runs import load_named_formation
from simfleet.world.scenario import RobotSpec

BURGER = RobotSpec(model="unicycle", v_max=0.22, w_max=2.84, turtlebot3="burger")


def test_bodies_start_with_their_control_points_outside_the_clearance_and_points_as_before() -> None:
    f = load_named_formation("hexagon")
    spec = BatchSpec(formation=f, method="proposed", robot=BURGER)
    assert spec.clearance > f.delta and spec.overlap_m == 2 * BURGER.footprint  # type: ignore[operator]
    assert spec.start_separation == pytest.approx(spec.clearance + 2 * BURGER.L + START_GAP_M)
    assert BatchSpec(formation=f, method="proposed", robot=RobotSpec(model="unicycle")).start_separation is None


@pytest.mark.parametrize("enabled", [True, False])
def test_a_shape_the_bodies_cannot_hold_is_refused_with_the_edge_and_robots_named(enabled: bool) -> None:
    waffle = RobotSpec(model="unicycle", turtlebot3="waffle_pi")
    with pytest.raises(ConfigError) as e:
        BatchSpec(formation=load_named_formation("hexagon"), method="proposed", robot=waffle,
                  safety=SafetySpec(enabled=enabled))  # fmt: skip
    (line,) = e.value.problems
    assert line.startswith("formation: edge 3-4 wants 0.4472 m between robots 3 and 4, below their clearance")
    assert "waffle_pi footprint" in line
    BatchSpec(formation=load_named_formation("square"), method="proposed", robot=waffle)  # 1 m apart: it fits
