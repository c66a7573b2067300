"""The fleet inventory renders each machine's configuration; Zenoh itself accepts every file, and on loopback the
rendered router, a robot's fleet file and its zenoh-bridge-ros2dds configuration authenticate as intended."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
from pathlib import Path
from typing import Any

import pytest
import yaml

from agent.errors import ConfigError
from agent.fleetfile import load_fleet
from agent.zconfig import load_zenoh_file, node_config, router_config
from bridge.inventory import load_inventory, render, unguarded
from tests.loopback import free_port, must_happen

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "deploy" / "inventory.example.yaml"


def test_the_example_inventory_renders_every_machine(tmp_path: Path) -> None:
    import zenoh

    inv, fleet = load_inventory(EXAMPLE)
    written = render(inv, fleet, tmp_path)
    rel = {str(p.relative_to(tmp_path)) for p in written}
    assert {"base/fleet.yaml", "base/router.json5", "base/triform.env", "base/units.txt", "make-certs.sh"} <= rel
    assert {"tb3_0/zenoh-bridge-ros2dds.json5", "tb3_1/rmw_zenohd.json5", "tb3_1/fleet.yaml"} <= rel
    assert "tb3_0/fleet.yaml" not in rel  # tb3_0's agent and bridge run on the base station
    for p in written:
        if p.suffix == ".json5":
            zenoh.Config.from_json5(p.read_text())  # Zenoh accepts it
    base = load_fleet(str(tmp_path / "base" / "fleet.yaml"))
    assert [r.cmd_vel for r in base.spec.robots] == ["Twist", "TwistStamped", "TwistStamped", "Twist"]
    assert [r.backend for r in base.spec.robots] == ["ros2dds", "rmw_zenoh", "dds", "dds"]
    assert [r.ros_domain_id for r in base.spec.robots] == [30, 31, 32, 33]
    assert base.spec.network.emulated is False and base.spec.zenoh.router == ["tls/base.local:7447"]
    tls, acl = base.spec.zenoh.tls, base.spec.zenoh.access_control
    assert tls is not None and tls.enable_mtls and str(tls.connect_certificate).endswith("/base.pem")
    assert str(tls.listen_certificate).endswith("/router.pem")
    assert acl is not None and acl["default_permission"] == "deny"
    cns = {cn for s in acl["subjects"] for cn in s["cert_common_names"]}
    assert cns == {"tb3_0", "tb3_1", "tb3_2", "tb3_3", "base", "monitor", "operator"}
    robot = load_fleet(str(tmp_path / "tb3_1" / "fleet.yaml"))  # through the robot's own rmw_zenohd
    assert robot.spec.zenoh.router == ["tcp/127.0.0.1:7447"] and robot.spec.zenoh.mode == "client"
    assert robot.spec.zenoh.access_control is None and robot.spec.zenoh.tls is None
    ros2dds = json.loads((tmp_path / "tb3_0" / "zenoh-bridge-ros2dds.json5").read_text())
    assert ros2dds["mode"] == "client" and ros2dds["plugins"]["ros2dds"]["namespace"] == "/tb3_0"
    assert ros2dds["plugins"]["ros2dds"]["domain"] == 30 and ros2dds["plugins"]["ros2dds"]["ros_localhost_only"]
    rmw = json.loads((tmp_path / "tb3_1" / "rmw_zenohd.json5").read_text())
    assert rmw["mode"] == "router" and rmw["listen"]["endpoints"] == ["tcp/127.0.0.1:7447", "tcp/[::1]:7447"]
    assert rmw["connect"]["endpoints"] == ["tls/base.local:7447"]
    assert rmw["transport"]["link"]["tls"]["connect_certificate"].endswith("/tb3_1.pem")
    env = (tmp_path / "tb3_1" / "triform.env").read_text()
    assert "ROS_DOMAIN_ID=31" in env and "TRIFORM_FLEET=/etc/triform/fleet.yaml" in env
    # zenoh-bridge-ros2dds takes a robot without ROS_DISTRO for Iron or later: tb3_0 runs Humble
    assert "ROS_DISTRO=humble" in (tmp_path / "tb3_0" / "triform.env").read_text()
    assert (tmp_path / "tb3_1" / "units.txt").read_text().split() == [
        "triform-bridge@tb3_1.service",
        "triform-guard@tb3_1.service",
        "triform-agent@tb3_1.service",
    ]
    assert "triform-bridge@tb3_0.service" in (tmp_path / "base" / "units.txt").read_text()
    bringup = (tmp_path / "tb3_2" / "BRINGUP.md").read_text()
    assert "namespace:=tb3_2" in bringup and "TURTLEBOT3_MODEL=waffle_pi" in bringup and "ROS_DOMAIN_ID=32" in bringup


def test_a_robot_with_together_runs_its_agent_and_bridge_as_one_unit_beside_its_guard(tmp_path: Path) -> None:
    data = yaml.safe_load(EXAMPLE.read_text())
    data["fleet"] = str(EXAMPLE.parent / data["fleet"])
    data["robots"][0].update(together=True)  # tb3_0: on the base station
    data["robots"][1].update(together=True)  # tb3_1: on the robot
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(data))
    inv, fleet = load_inventory(path)
    out = tmp_path / "out"
    render(inv, fleet, out)
    assert (out / "tb3_1" / "units.txt").read_text().split() == [
        "triform-robot@tb3_1.service",
        "triform-guard@tb3_1.service",
    ]
    base = (out / "base" / "units.txt").read_text().split()
    assert "triform-robot@tb3_0.service" in base and "triform-guard@tb3_0.service" in base
    assert not any(u.startswith(("triform-agent@tb3_0", "triform-bridge@tb3_0")) for u in base)
    assert "triform-agent@tb3_2.service" in base  # the others as before
    assert (
        "systemctl enable --now triform-robot@tb3_1 triform-guard@tb3_1" in (out / "tb3_1" / "BRINGUP.md").read_text()
    )
    units = {p.name.replace("@.service", "@") for p in (REPO / "deploy" / "systemd").glob("*.service")}
    rendered = {u.split("@")[0] + "@" for f in out.glob("*/units.txt") for u in f.read_text().split() if "@" in u}
    assert rendered <= units  # every unit rendered is one deploy/systemd has


def test_a_robot_running_its_own_agent_and_bridge_reaches_them_through_its_own_router(tmp_path: Path) -> None:
    data = yaml.safe_load(EXAMPLE.read_text())
    data["fleet"] = str(EXAMPLE.parent / data["fleet"])
    data["robots"][0].update(runs="robot", local_port=7500)  # tb3_0: ros2dds
    data["robots"][2].update(runs="robot")  # tb3_2: dds, no Zenoh on the robot's side
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(data))
    inv, fleet = load_inventory(path)
    out = tmp_path / "out"
    render(inv, fleet, out)
    ros2dds = json.loads((out / "tb3_0" / "zenoh-bridge-ros2dds.json5").read_text())
    assert ros2dds["mode"] == "router" and ros2dds["listen"]["endpoints"] == ["tcp/127.0.0.1:7500", "tcp/[::1]:7500"]
    assert ros2dds["connect"]["endpoints"] == ["tls/base.local:7447"]
    assert ros2dds["transport"]["link"]["tls"]["connect_certificate"].endswith("/tb3_0.pem")
    local = load_fleet(str(out / "tb3_0" / "fleet.yaml"))
    assert local.spec.zenoh.router == ["tcp/127.0.0.1:7500"] and local.spec.zenoh.tls is None
    dds = load_fleet(str(out / "tb3_2" / "fleet.yaml"))  # its bridge speaks DDS on the robot, Zenoh to the base
    assert dds.spec.zenoh.router == ["tls/base.local:7447"] and dds.spec.zenoh.tls is not None
    assert str(dds.spec.zenoh.tls.connect_certificate).endswith("/tb3_2.pem")


def test_only_zenoh_backends_on_the_base_are_named_as_unstoppable_when_their_router_is_lost(tmp_path: Path) -> None:
    data = yaml.safe_load(EXAMPLE.read_text())
    data["fleet"] = str(EXAMPLE.parent / data["fleet"])
    data["robots"][1].update(runs="base")  # tb3_1: rmw_zenoh; tb3_0 (ros2dds) is on the base already
    data["robots"][2].update(runs="robot")  # tb3_2: dds, stops on a lost router in either placement
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(data))
    inv, _ = load_inventory(path)
    assert [line.split(":")[0] for line in unguarded(inv)] == ["tb3_0", "tb3_1"]
    assert "rmw_zenoh with runs: base" in unguarded(inv)[1]
    for r in data["robots"]:
        r["runs"] = "robot"
    path.write_text(yaml.safe_dump(data))
    assert unguarded(load_inventory(path)[0]) == []


def test_inventory_errors_name_the_file_and_field(tmp_path: Path) -> None:
    data = yaml.safe_load(EXAMPLE.read_text())
    data["fleet"] = str(EXAMPLE.parent / data["fleet"])
    data["robots"][1]["distro"] = "humble"  # rmw_zenoh on Humble (0.1.x): keys without type hashes
    bad = tmp_path / "inv.yaml"
    bad.write_text(yaml.safe_dump(data))
    _, humble = load_inventory(bad)
    assert humble.robot("tb3_1").rmw_zenoh.type_hash == "none" and humble.robot("tb3_1").cmd_vel == "Twist"
    data = yaml.safe_load(EXAMPLE.read_text())
    data["fleet"] = str(EXAMPLE.parent / data["fleet"])
    data["robots"][3]["name"] = "tb3_9"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"inv\.yaml: robots: .*tb3_9.* in the inventory"):
        load_inventory(bad)
    data["fleet"] = "no-such-fleet.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"inv\.yaml: fleet: no-such-fleet\.yaml: no such file"):
        load_inventory(bad)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")
def test_rendered_configuration_on_loopback(tmp_path: Path) -> None:
    import zenoh

    data = yaml.safe_load(EXAMPLE.read_text())
    data["fleet"] = str(EXAMPLE.parent / data["fleet"])
    port = free_port()
    data["base"] = {"host": "localhost", "port": port}
    data["paths"] = {"config": str(tmp_path / "out"), "certs": str(tmp_path / "out" / "certs")}
    data["robots"][1]["local_port"] = free_port()  # tb3_1's own rmw_zenohd
    inv_path = tmp_path / "inventory.yaml"
    inv_path.write_text(yaml.safe_dump(data))
    inv, fleet = load_inventory(inv_path)
    out = tmp_path / "out"
    render(inv, fleet, out)
    env = {**os.environ, "MAKE_CERTS": str(REPO / "deploy" / "make-certs.sh")}
    subprocess.run(["bash", str(out / "make-certs.sh")], check=True, capture_output=True, env=env, timeout=120)
    base = load_fleet(str(out / "base" / "fleet.yaml"))
    got: list[str] = []
    lock = threading.Lock()

    def on_sample(s: Any) -> None:
        with lock:
            got.append(str(s.key_expr))

    router: Any = zenoh.open(router_config(base.spec.zenoh, source="base/fleet.yaml"))
    try:
        monitor_cfg = node_config(base.spec.zenoh)  # the base identity, as the base's agents and bridges
        with zenoh.open(monitor_cfg) as base_session:
            for key in (f"{fleet.name}/**", "tb3_0/*", "tb3_1/*"):  # what base processes subscribe to
                base_session.declare_subscriber(key, on_sample)
            rmw_zenohd = load_zenoh_file(out / "tb3_1" / "rmw_zenohd.json5")
            bridge_cfg = load_zenoh_file(out / "tb3_0" / "zenoh-bridge-ros2dds.json5")
            with zenoh.open(rmw_zenohd) as tb3_1, zenoh.open(bridge_cfg) as tb3_0_bridge:
                # the base's subscriptions reach each robot's side before it puts: they precede the base's token
                fence = f"{fleet.name}/base/alive/fence"
                tokens_seen = {"tb3_1": threading.Event(), "tb3_0": threading.Event()}
                tb3_1.liveliness().declare_subscriber(fence, lambda _: tokens_seen["tb3_1"].set(), history=True)
                tb3_0_bridge.liveliness().declare_subscriber(fence, lambda _: tokens_seen["tb3_0"].set(), history=True)
                with base_session.liveliness().declare_token(fence):
                    must_happen(lambda: all(e.is_set() for e in tokens_seen.values()), what="the base's token at both")
                tb3_1.put("tb3_0/cmd_vel", b"tb3_1 commanding tb3_0")
                tb3_1.put(f"{fleet.name}/tb3_1/rel/out", b"tb3_1")  # after its forbidden put, on the same route
                tb3_0_bridge.put("tb3_1/cmd_vel", b"tb3_0 commanding tb3_1")
                tb3_0_bridge.put("tb3_0/odom", b"odom of tb3_0")

                def keys_got() -> list[str]:
                    with lock:
                        return sorted(got)

                own = sorted(["tb3_0/odom", f"{fleet.name}/tb3_1/rel/out"])
                must_happen(lambda: set(own) <= set(keys_got()), what="the robots' own keys at the base")
                assert keys_got() == own  # neither robot's command to the other got through
    finally:
        router.close()


def test_the_committed_example_is_what_the_example_inventory_renders(tmp_path: Path) -> None:
    inv, fleet = load_inventory(EXAMPLE)
    rendered = {str(p.relative_to(tmp_path)): p.read_text() for p in render(inv, fleet, tmp_path)}
    committed_dir = REPO / "deploy" / "example"
    committed = {str(p.relative_to(committed_dir)): p.read_text() for p in committed_dir.rglob("*") if p.is_file()}
    hint = "rerun: triform deploy render deploy/inventory.example.yaml --out deploy/example"
    assert sorted(committed) == sorted(rendered), hint
    for rel, text in rendered.items():
        assert committed[rel] == text, f"deploy/example/{rel} is stale; {hint}"


def test_a_ros2dds_robot_with_an_amcl_pose_source_has_its_bridge_route_amcl_pose() -> None:
    from bridge.inventory import robot_zenoh_config

    inv, _ = load_inventory(EXAMPLE)
    tb3_0 = next(r for r in inv.robots if r.name == "tb3_0")  # ros2dds
    plain = robot_zenoh_config(inv, tb3_0)
    amcl = robot_zenoh_config(inv, tb3_0, "/amcl_pose")
    assert plain is not None and amcl is not None
    assert plain[1]["plugins"]["ros2dds"]["allow"]["publishers"] == ["/odom"]
    assert amcl[1]["plugins"]["ros2dds"]["allow"]["publishers"] == ["/odom", "/amcl_pose"]


def sites_inventory(tmp_path: Path, links: str, **changes: Any) -> Path:
    data = yaml.safe_load(EXAMPLE.read_text())
    data["fleet"] = str(EXAMPLE.parent / data["fleet"])
    data["sites"] = [{"name": "lab2", "host": "lab2.local"}, {"name": "lab3", "host": "10.0.0.3", "port": 7448}]
    data["site_links"] = links
    data["robots"][1]["site"] = "lab2"  # rmw_zenoh, runs: robot: its own router links to lab2's
    data["robots"][2].update(site="lab3")  # dds, runs: base: its agent, bridge and guard on the lab3 station
    data.update(changes)
    path = tmp_path / "inv.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize(
    ("links", "lab3_links"), [("chain", ["lab2.local:7447"]), ("mesh", ["base.local:7447", "lab2.local:7447"])]
)
def test_sites_render_linked_routers_with_their_own_certificates(
    tmp_path: Path, links: str, lab3_links: list[str]
) -> None:
    import zenoh

    inv, fleet = load_inventory(sites_inventory(tmp_path, links))
    out = tmp_path / "out"
    render(inv, fleet, out)
    lab2 = json.loads((out / "lab2" / "router.json5").read_text())
    lab3 = json.loads((out / "lab3" / "router.json5").read_text())
    assert lab2["connect"]["endpoints"] == ["tls/base.local:7447"]
    assert lab3["connect"]["endpoints"] == [f"tls/{e}" for e in lab3_links]
    assert lab3["listen"]["endpoints"] == ["tls/0.0.0.0:7448"]
    assert lab3["transport"]["link"]["tls"]["listen_certificate"].endswith("/router-lab3.pem")
    assert lab3["transport"]["link"]["tls"]["connect_certificate"].endswith("/router-lab3.pem")
    for cfg in (lab2, lab3):
        zenoh.Config.from_json5(json.dumps(cfg))  # Zenoh accepts it
        routers = next(s for s in cfg["access_control"]["subjects"] if s["id"] == "routers")
        assert routers["cert_common_names"] == ["router", "router-lab2", "router-lab3"]
    base_acl = json.loads((out / "base" / "router.json5").read_text())["access_control"]
    assert base_acl == lab2["access_control"]  # one policy on every router
    station = load_fleet(str(out / "lab3" / "fleet.yaml"))
    assert station.spec.zenoh.router == ["tls/10.0.0.3:7448"] and station.spec.zenoh.tls is not None
    assert str(station.spec.zenoh.tls.connect_certificate).endswith("/lab3.pem")
    assert (out / "lab3" / "units.txt").read_text().split() == [
        "triform-site-router.service", "triform-bridge@tb3_2.service", "triform-guard@tb3_2.service",
        "triform-agent@tb3_2.service",
    ]  # fmt: skip
    assert "tb3_2" not in (out / "base" / "units.txt").read_text()
    robot_router = json.loads((out / "tb3_1" / "rmw_zenohd.json5").read_text())
    assert robot_router["connect"]["endpoints"] == ["tls/lab2.local:7447"]
    certs = (out / "make-certs.sh").read_text()
    assert "-s DNS:lab2.local router-lab2" in certs and "-s DNS:10.0.0.3 router-lab3" in certs
    assert " lab2 lab3 " in certs
    assert "on the lab3 station, on the lab3 router" in (out / "tb3_2" / "BRINGUP.md").read_text()


def test_site_errors_name_the_field(tmp_path: Path) -> None:
    data = yaml.safe_load(sites_inventory(tmp_path, "chain").read_text())
    data["robots"][0]["site"] = "lab9"
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_inventory(tmp_path / "bad.yaml")
    assert err.value.problems == ["robots: site lab9 is not one of sites (lab2, lab3)"]
    data["robots"][0]["site"] = None
    data["sites"][0]["name"] = "tb3_3"
    data["robots"][1]["site"] = None
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_inventory(tmp_path / "bad.yaml")
    assert err.value.problems == ["sites: names must differ from each other and from the robots', repeated: tb3_3"]
    data["sites"][0]["name"] = "router"
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_inventory(tmp_path / "bad.yaml")
    assert len(err.value.problems) == 1 and "sites[0].name" in err.value.problems[0]
