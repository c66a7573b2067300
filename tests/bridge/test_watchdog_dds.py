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
from simfleet.dds_cli import stand_in_specs  # noqa: E402
from simfleet.dds_robots import DdsFleet, DdsTurtleBot  # noqa: E402
from simfleet.fleet import FleetRun, RunOptions  # noqa: E402
from simfleet.fleet_cli import with_backend  # noqa: E402
from tests.loopback import must_happen  # noqa: E402

SLACK_S = 0.5
"""Allowance on top of the timeout: one bridge tick (50 ms), DDS delivery, and a loaded 2-core machine."""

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


def moving(robot: DdsTurtleBot) -> bool:
    t = robot.commands.last_nonzero_monotonic
    return t is not None and time.monotonic() - t < 0.3


def stopped_within(robot: DdsTurtleBot, since: float, timeout_s: float) -> float:
    """Seconds from ``since`` to the first zero command; asserts that it came in time and that it stayed zero."""
    must_happen(lambda: any(t > since and v == 0.0 and w == 0.0 for t, v, w in robot.commands.history), timeout=10.0,
             what=f"a zero command to {robot.spec.name}")  # fmt: skip
    history = [h for h in robot.commands.history if h[0] > since]
    first_zero = next(t for t, v, w in history if v == 0.0 and w == 0.0)
    delay = first_zero - since
    assert delay <= timeout_s + SLACK_S, f"{robot.spec.name} got zero velocity {delay:.2f} s after, not {timeout_s}"
    time.sleep(1.0)
    after = [(v, w) for t, v, w in robot.commands.history if t > first_zero]
    assert after and all(c == (0.0, 0.0) for c in after), f"{robot.spec.name} was driven again: {after[:5]}"
    assert robot.applied == (0.0, 0.0)
    return delay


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
