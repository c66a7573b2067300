"""The deploy configuration end to end on loopback: every robot's agent and bridge with that robot's own
certificate, the base router enforcing the fleet policy, the robots played on DDS by stand-ins.

This is ``runs: robot`` for every robot of an inventory: the files come from ``triform deploy render`` and the
certificates from the rendered ``make-certs.sh``; nothing of the base station's identity is used by the robots.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from bridge.ddsconfig import unused_domain_id, use_loopback

use_loopback()
pytest.importorskip("cyclonedds")

from agent.fleetfile import load_fleet  # noqa: E402
from agent.kinematics import control_point  # noqa: E402
from agent.metrics import shape_error, shape_tolerance  # noqa: E402
from bridge.inventory import load_inventory, render  # noqa: E402
from simfleet.dds_cli import stand_in_specs  # noqa: E402
from simfleet.dds_robots import DdsFleet  # noqa: E402
from simfleet.processes import ProcessFleet, wait_port  # noqa: E402
from tests.loopback import free_port, must_happen  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "deploy" / "inventory.example.yaml"

pytestmark = [
    pytest.mark.multiprocess,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl"),
]


def test_robots_with_their_own_identities_form_the_square(tmp_path: Path) -> None:
    domain = unused_domain_id()
    port = free_port()
    inv_data = yaml.safe_load(EXAMPLE.read_text())
    inv_data["fleet"] = str(EXAMPLE.parent / inv_data["fleet"])
    inv_data["base"] = {"host": "localhost", "port": port}
    out = tmp_path / "out"
    inv_data["paths"] = {"config": str(out), "certs": str(out / "certs")}
    for r in inv_data["robots"]:
        r.update(backend="dds", runs="robot", ros_domain_id=domain)
    inv_path = tmp_path / "lab.yaml"
    inv_path.write_text(yaml.safe_dump(inv_data))
    inv, fleet = load_inventory(inv_path)
    render(inv, fleet, out)
    env = {**os.environ, "MAKE_CERTS": str(REPO / "deploy" / "make-certs.sh")}
    subprocess.run(["bash", str(out / "make-certs.sh")], check=True, capture_output=True, env=env, timeout=120)
    robot_files = {r.name: load_fleet(str(out / r.name / "fleet.yaml")) for r in inv.robots}
    for name, f in robot_files.items():  # each robot holds its own certificate only
        assert f.spec.zenoh.tls is not None and str(f.spec.zenoh.tls.connect_certificate).endswith(f"/{name}.pem")
        assert f.spec.zenoh.access_control is None
    names = fleet.robot_names
    targets = fleet.formation.targets
    tol = shape_tolerance(targets)
    with DdsFleet(stand_in_specs(fleet)) as robots, ProcessFleet(tmp_path / "logs") as procs:
        procs.start("router", "router", ["router", "--fleet", str(out / "base" / "fleet.yaml")])
        assert wait_port("localhost", port, 60.0), "the base router did not listen"
        for n in names:
            procs.start(f"bridge-{n}", "bridge", ["bridge", "--fleet", str(out / n / "fleet.yaml"), "--robot", n])
            procs.start(f"agent-{n}", "agent", ["agent", "--fleet", str(out / n / "fleet.yaml"), "--robot", n])

        def formed() -> bool:
            procs.check_alive()
            err = float(shape_error(control_point(robots.world_poses(names), fleet.spec.control.L), targets))
            return err < tol

        must_happen(formed, timeout=120.0, what="the square, every robot on its own identity")
        time.sleep(2.0)
        assert formed(), "the formation did not hold"
        procs.stop_group("agent")
        procs.stop_group("bridge")
        logs = {n: robots[n].commands for n in names}
    for n, log in logs.items():
        v_max, w_max = fleet.limits(n)
        assert log.received > 100 and log.over_limit == 0
        assert log.max_abs_linear <= v_max + 1e-12 and log.max_abs_angular <= w_max + 1e-12
        assert log.last == (0.0, 0.0)
