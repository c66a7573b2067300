"""No agent or bridge death leaves a robot moving beyond its timeout on the backends that reach real TurtleBot3s.

``test_deaths`` kills every kind of process under simulated robots; here the robots are the TurtleBot3 stand-ins of
each backend (plain DDS, zenoh-bridge-ros2dds, rmw_zenoh: ``simfleet.standins``), the bridges and guards of
``fleet up`` reach them through that backend, and each stand-in records every command it is sent: the robot's
side of the story. While the robots drive towards the square, one robot's agent and another robot's bridge are
killed with SIGKILL at the same moment: the first must be stopped by its bridge's watchdog (``timeouts.command_s``),
the second by its guard, which sends zero through the backend as soon as the bridge's liveliness token is gone
(on DDS from a participant of its own). The supervision restarts both, and the square forms.
"""

from __future__ import annotations

import os
import signal
import time
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bridge.ddsconfig import unused_domain_id, use_loopback

use_loopback()

from agent.fleetfile import Fleet, build_fleet, load_fleet  # noqa: E402
from simfleet.launch.cli import with_backend  # noqa: E402
from simfleet.launch.fleet import FleetRun, RestartPolicy, RunOptions  # noqa: E402
from simfleet.standins.cli import stand_in_specs  # noqa: E402
from tests.loopback import must_happen  # noqa: E402
from tests.standins import SLACK_S, moving, stopped_within  # noqa: E402

pytestmark = pytest.mark.multiprocess
BACKENDS = ("dds", "ros2dds", "rmw_zenoh")


def backend_fleet(backend: str) -> Fleet:
    base = load_fleet("exp1-square-line")
    data = with_backend(base, backend).spec.model_dump(mode="json", by_alias=True)
    data["formation"] = base.formation.to_spec()
    domain = unused_domain_id()
    for r in data["robots"]:
        r["ros_domain_id"] = domain
    return build_fleet(data, f"square on {backend}")


def stand_ins(backend: str, fleet: Fleet, router: str) -> AbstractContextManager[Any]:
    specs = stand_in_specs(fleet)
    if backend == "dds":
        pytest.importorskip("cyclonedds")
        from simfleet.standins.dds import DdsFleet

        return DdsFleet(specs)
    if backend == "ros2dds":
        from simfleet.standins.ros2dds import Ros2DdsFleet

        return Ros2DdsFleet(specs, router)
    from simfleet.standins.rmw_zenoh import RmwZenohFleet

    return RmwZenohFleet(specs, router)


def kill_agent_and_bridge(tmp_path: Path, backend: str, wait_s: float = 0.0) -> tuple[float, float, float]:
    """One fleet on ``backend``: ``wait_s`` (s) after both robots are driven, tb3_0's agent and tb3_2's bridge are
    killed at once; both robots must get zero within the timeout, both processes come back and the square forms.
    Seconds from the deaths to each robot's first zero command, and the timeout (s)."""
    fleet = backend_fleet(backend)
    timeout = fleet.spec.timeouts.command_s
    opts = RunOptions(robots=backend, record=False, restart=RestartPolicy())
    with FleetRun(fleet, tmp_path, opts) as run, stand_ins(backend, fleet, run.router) as robots:
        agent_of, bridge_of = "tb3_0", "tb3_2"

        def both_driven() -> bool:
            return moving(robots[agent_of]) and moving(robots[bridge_of])

        must_happen(both_driven, timeout=60.0, what="both robots driven")
        if wait_s > 0.0:
            time.sleep(wait_s)  # the random moment of the deaths, not a wait for an event
            must_happen(both_driven, timeout=1.0, what="both robots still driven at the moment of the deaths")
        procs = run.procs.procs
        starts = {n: procs[n].starts for n in (f"agent-{agent_of}", f"bridge-{bridge_of}")}
        since = time.monotonic()
        for name in starts:
            os.killpg(procs[name].pid or 0, signal.SIGKILL)
        delays = {r: stopped_within(robots[r], since, timeout) for r in (agent_of, bridge_of)}
        assert run.wait_until(lambda: all(procs[n].starts > s for n, s in starts.items()), 60.0), "not restarted"
        assert run.wait_until(run.formed, 120.0), f"no square after the restarts: {run.monitor.last_error()}"
        res = run.finish()
        logs = {n: robots[n].commands for n in fleet.robot_names}
    guard = res.reports[f"guard-{bridge_of}"]["counters"]
    assert guard["holds"] >= 1 and guard["link_errors"] == 0, guard  # the guard, not a watchdog, stopped it
    for n, log in logs.items():
        v_max, w_max = fleet.limits(n)
        assert log.max_abs_linear <= v_max + 1e-12 and log.max_abs_angular <= w_max + 1e-12, n
        assert log.last == (0.0, 0.0), n
    return delays[agent_of], delays[bridge_of], timeout


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_agent_and_a_bridge_killed_at_once_stop_their_robots_within_the_timeout(
    tmp_path: Path, backend: str
) -> None:
    agent, bridge, timeout = kill_agent_and_bridge(tmp_path, backend)
    print(f"{backend}: zero {agent:.3f} s after the agent's death, {bridge:.3f} s after the "
          f"bridge's (timeout {timeout:g} s)")  # fmt: skip


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("backend", BACKENDS)
def test_twenty_agent_and_bridge_deaths_at_random_moments_stop_their_robots_within_the_timeout(
    tmp_path: Path, backend: str
) -> None:
    """20 fleets per backend, the deaths at a random moment up to 2 s after both robots are driven (the square
    forms in about 6 s, so the robots are still on their way); prints the largest and mean delay per process."""
    rng = np.random.default_rng(7)
    got = [kill_agent_and_bridge(tmp_path / f"run{i}", backend, float(rng.uniform(0.0, 2.0))) for i in range(20)]
    timeout = got[0][2]
    agent, bridge = np.array([g[0] for g in got]), np.array([g[1] for g in got])
    assert len(got) == 20 and agent.max() <= timeout + SLACK_S and bridge.max() <= timeout + SLACK_S
    print(f"{backend}: 20 deaths each, zero after the agent's death max {agent.max():.3f} s mean {agent.mean():.3f}"
          f" s, after the bridge's max {bridge.max():.3f} s mean {bridge.mean():.3f} s"
          f" (timeout {timeout:g} s)")  # fmt: skip
