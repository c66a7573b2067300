"""The bridge sends zero velocity within its timeout when the agent, the router or the odometry goes away.

Real processes (router, agents, bridges on the ``dds`` backend) and TurtleBot3 stand-ins on Cyclone DDS in this
process, which record every command a robot receives: the robot's side of the story.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from bridge.ddsconfig import unused_domain_id, use_loopback

use_loopback()
pytest.importorskip("cyclonedds")

from agent.fleetfile import Fleet, load_fleet  # noqa: E402
from simfleet.launch.cli import with_backend  # noqa: E402
from simfleet.launch.fleet import FleetRun, RunOptions  # noqa: E402
from simfleet.standins.cli import stand_in_specs  # noqa: E402
from simfleet.standins.dds import DdsFleet  # noqa: E402
from tests.loopback import must_happen  # noqa: E402
from tests.standins import moving, stopped_within  # noqa: E402

pytestmark = pytest.mark.multiprocess


@pytest.fixture
def running(tmp_path: Path) -> Iterator[tuple[FleetRun, DdsFleet, Fleet]]:
    domain = unused_domain_id()
    base = load_fleet("exp1-square-line")
    data = with_backend(base, "dds").spec.model_dump(mode="json", by_alias=True)
    data["formation"] = base.formation.to_spec()
    for r in data["robots"]:
        r["ros_domain_id"] = domain
    from agent.fleetfile import build_fleet

    fleet = build_fleet(data, "square on dds")
    with (
        DdsFleet(stand_in_specs(fleet)) as robots,
        FleetRun(fleet, tmp_path, RunOptions(robots="dds", record=False)) as run,
    ):
        must_happen(lambda: all(moving(robots[n]) for n in fleet.robot_names), timeout=60.0, what="every robot driven")
        yield run, robots, fleet


def test_agent_killed(running: tuple[FleetRun, DdsFleet, Fleet]) -> None:
    run, robots, fleet = running
    since = time.monotonic()
    run.kill("agent-tb3_0")
    stopped_within(robots["tb3_0"], since, fleet.spec.timeouts.command_s)


def test_router_killed(running: tuple[FleetRun, DdsFleet, Fleet]) -> None:
    run, robots, fleet = running
    since = time.monotonic()
    run.kill("router")
    for name in fleet.robot_names:
        stopped_within(robots[name], since, fleet.spec.timeouts.command_s)


def test_odometry_gone(running: tuple[FleetRun, DdsFleet, Fleet]) -> None:
    _, robots, fleet = running
    since = time.monotonic()
    robots["tb3_1"].mute_odometry()
    stopped_within(robots["tb3_1"], since, fleet.spec.timeouts.odom_s)
