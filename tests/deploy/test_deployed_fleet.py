"""The deploy configuration end to end on loopback: every robot's agent and bridge with that robot's own
certificate, the base router enforcing the fleet policy, the robots played by stand-ins (on DDS, or on Zenoh
behind each robot's own router).

This is ``runs: robot`` for every robot of an inventory: the files come from ``triform deploy render`` and the
certificates from the rendered ``make-certs.sh``; nothing of the base station's identity is used by the robots.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from bridge.ddsconfig import unused_domain_id, use_loopback

use_loopback()
pytest.importorskip("cyclonedds")

from agent.fleetfile import Fleet, load_fleet  # noqa: E402
from agent.kinematics import control_point  # noqa: E402
from agent.metrics import shape_error, shape_tolerance  # noqa: E402
from bridge.inventory import Inventory, load_inventory, render  # noqa: E402
from simfleet.launch.processes import ProcessFleet, wait_port  # noqa: E402
from simfleet.standins.cli import stand_in_specs  # noqa: E402
from simfleet.standins.dds import DdsFleet  # noqa: E402
from simfleet.standins.rmw_zenoh import RmwZenohFleet  # noqa: E402
from simfleet.standins.ros2dds import Ros2DdsFleet  # noqa: E402
from simfleet.standins.tb3 import StandInFleet  # noqa: E402
from tests.loopback import free_port, must_happen  # noqa: E402
from tests.standins import stopped_within  # noqa: E402

HELD_COMMANDS = 40
"""Commands each robot is sent while the formed square must hold: two seconds of its bridge at 20 Hz."""

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "deploy" / "inventory.example.yaml"

pytestmark = [
    pytest.mark.multiprocess,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl"),
]


def render_lab(
    tmp_path: Path, sites: dict[str, int] | None = None, site_of: dict[str, str] | None = None, **robot: Any
) -> tuple[Inventory, Fleet, Path, int]:
    """The example inventory on loopback with every robot's fields set to ``robot``, rendered, certificates made;
    ``sites`` (name -> port) are further routers on localhost, ``site_of`` (robot -> site) the robots that join one.

    Returns the inventory, its deployed fleet, the output folder and the base router's port.
    """
    port = free_port()
    inv_data = yaml.safe_load(EXAMPLE.read_text())
    inv_data["fleet"] = str(EXAMPLE.parent / inv_data["fleet"])
    inv_data["base"] = {"host": "localhost", "port": port}
    if sites:
        inv_data["sites"] = [{"name": n, "host": "localhost", "port": p} for n, p in sites.items()]
    out = tmp_path / "out"
    inv_data["paths"] = {"config": str(out), "certs": str(out / "certs")}
    for r in inv_data["robots"]:
        r.update(robot, local_port=free_port())
        if site_of and r["name"] in site_of:
            r["site"] = site_of[r["name"]]
    inv_path = tmp_path / "lab.yaml"
    inv_path.write_text(yaml.safe_dump(inv_data))
    inv, fleet = load_inventory(inv_path)
    render(inv, fleet, out)
    env = {**os.environ, "MAKE_CERTS": str(REPO / "deploy" / "make-certs.sh")}
    subprocess.run(["bash", str(out / "make-certs.sh")], check=True, capture_output=True, env=env, timeout=120)
    return inv, fleet, out, port


def start_each_robots_processes(procs: ProcessFleet, out: Path, names: list[str]) -> None:
    """Every robot's bridge and agent, each from that robot's own rendered fleet file."""
    for n in names:
        procs.start(f"bridge-{n}", "bridge", ["bridge", "--fleet", str(out / n / "fleet.yaml"), "--robot", n])
        procs.start(f"agent-{n}", "agent", ["agent", "--fleet", str(out / n / "fleet.yaml"), "--robot", n])


def formed_on(robots: StandInFleet[Any], fleet: Fleet, procs: ProcessFleet) -> bool:
    """No process died, and the stand-ins' control points make the formation (shape error below the tolerance)."""
    procs.check_alive()
    targets = fleet.formation.targets
    cp = control_point(robots.world_poses(fleet.robot_names), fleet.spec.control.L)
    return float(shape_error(cp, targets)) < shape_tolerance(targets)


def test_robots_with_their_own_identities_form_the_square(tmp_path: Path) -> None:
    inv, fleet, out, port = render_lab(tmp_path, backend="dds", runs="robot", ros_domain_id=unused_domain_id())
    robot_files = {r.name: load_fleet(str(out / r.name / "fleet.yaml")) for r in inv.robots}
    for name, f in robot_files.items():  # each robot holds its own certificate only
        assert f.spec.zenoh.tls is not None and str(f.spec.zenoh.tls.connect_certificate).endswith(f"/{name}.pem")
        assert f.spec.zenoh.access_control is None
    names = fleet.robot_names
    with DdsFleet(stand_in_specs(fleet)) as robots, ProcessFleet(tmp_path / "logs") as procs:
        procs.start("router", "router", ["router", "--fleet", str(out / "base" / "fleet.yaml")])
        assert wait_port("localhost", port, 60.0), "the base router did not listen"
        start_each_robots_processes(procs, out, names)
        must_happen(
            lambda: formed_on(robots, fleet, procs), timeout=120.0, what="the square, every robot on its own identity"
        )
        held_from = {n: robots[n].commands.received for n in names}

        def held() -> bool:
            assert formed_on(robots, fleet, procs), "the formation did not hold"
            return all(robots[n].commands.received >= held_from[n] + HELD_COMMANDS for n in names)

        must_happen(held, timeout=60.0, what=f"the square held over {HELD_COMMANDS} more commands to each robot")
        procs.stop_group("agent")
        procs.stop_group("bridge")
        logs = {n: robots[n].commands for n in names}
    for n, log in logs.items():
        v_max, w_max = fleet.limits(n)
        assert log.received > 100 and log.over_limit == 0
        assert log.max_abs_linear <= v_max + 1e-12 and log.max_abs_angular <= w_max + 1e-12
        assert log.last == (0.0, 0.0)


@pytest.mark.parametrize("backend", ["ros2dds", pytest.param("rmw_zenoh", marks=pytest.mark.slow)])
def test_a_robot_with_its_own_agent_and_bridge_stops_itself_when_the_base_router_is_lost(
    tmp_path: Path, backend: str
) -> None:
    """``runs: robot`` on a Zenoh backend: agent and bridge connect to the robot's own router (zenoh-bridge-ros2dds
    or rmw_zenohd, played by a router session from the rendered file), which holds the robot's certificate and
    links to the base; when the base router dies the robot's commands still have a way to it, and it stops."""
    inv, fleet, out, port = render_lab(tmp_path, backend=backend, runs="robot", distro="jazzy", ros_domain_id=40)
    local = {r.name: f"tcp/127.0.0.1:{r.local_port}" for r in inv.robots}
    router_file = {"ros2dds": "zenoh-bridge-ros2dds.json5", "rmw_zenoh": "rmw_zenohd.json5"}[backend]
    for r in inv.robots:  # the robot's processes reach only its own router, on loopback, without a certificate
        f = load_fleet(str(out / r.name / "fleet.yaml"))
        assert f.spec.zenoh.router == [local[r.name]] and f.spec.zenoh.tls is None
    names = fleet.robot_names
    stand_ins = Ros2DdsFleet if backend == "ros2dds" else RmwZenohFleet
    with ProcessFleet(tmp_path / "logs") as procs:
        procs.start("router", "router", ["router", "--fleet", str(out / "base" / "fleet.yaml")])
        assert wait_port("localhost", port, 60.0), "the base router did not listen"
        for r in inv.robots:
            procs.start(
                f"robot-router-{r.name}", "robot-router", ["router", "--config", str(out / r.name / router_file)]
            )
            assert wait_port("127.0.0.1", r.local_port, 60.0), f"{r.name}'s own router did not listen"
        with stand_ins(stand_in_specs(fleet), local.__getitem__) as robots:
            start_each_robots_processes(procs, out, names)
            must_happen(
                lambda: formed_on(robots, fleet, procs),
                timeout=120.0,
                what=f"the square through each robot's own {backend} router",
            )
            procs.kill("router")
            since = time.monotonic()
            for n in names:
                stopped_within(robots[n], since, fleet.spec.timeouts.command_s)
            procs.stop_group("agent")
            procs.stop_group("bridge")
            assert all(robots[n].commands.last == (0.0, 0.0) for n in names)
            assert all(robots[n].commands.over_limit == 0 for n in names)


def test_a_fleet_across_two_linked_routers_forms_the_square_with_tls_and_access_control(tmp_path: Path) -> None:
    """An inventory with a second site: tb3_2 and tb3_3 join the site's router, which links to the base's over mTLS
    with its own certificate; both routers enforce the fleet policy. Every robot's agent and bridge run on the robot
    with its own certificate (``dds``, ``runs: robot``), so neighbours on the two sites hear each other only across
    the link between the routers."""
    site_port = free_port()
    _, fleet, out, port = render_lab(
        tmp_path, {"lab2": site_port}, {"tb3_2": "lab2", "tb3_3": "lab2"},
        backend="dds", runs="robot", ros_domain_id=unused_domain_id(),
    )  # fmt: skip
    for name, router in (("tb3_0", port), ("tb3_3", site_port)):
        assert load_fleet(str(out / name / "fleet.yaml")).spec.zenoh.router == [f"tls/localhost:{router}"]
    names = fleet.robot_names
    with DdsFleet(stand_in_specs(fleet)) as robots, ProcessFleet(tmp_path / "logs") as procs:
        procs.start("router", "router", ["router", "--fleet", str(out / "base" / "fleet.yaml")])
        assert wait_port("localhost", port, 60.0), "the base router did not listen"
        site = ["router", "--config", str(out / "lab2" / "router.json5"), "--fleet", str(out / "lab2" / "fleet.yaml")]
        procs.start("router-lab2", "router", site)
        assert wait_port("localhost", site_port, 60.0), "the site router did not listen"
        start_each_robots_processes(procs, out, names)
        must_happen(lambda: formed_on(robots, fleet, procs), timeout=120.0, what="the square across the two routers")
        procs.stop_group("agent")
        procs.stop_group("bridge")
        logs = {n: robots[n].commands for n in names}
    for n, log in logs.items():
        assert log.received > 50 and log.over_limit == 0 and log.last == (0.0, 0.0), n
