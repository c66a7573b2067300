"""The ``dds`` and ``rclpy`` backends against real ROS 2 nodes: TurtleBot3 stand-ins in rclpy (Jazzy's Fast DDS
2.14, Kilted's Fast DDS 3.2), from the wheels ``scripts/ros2-venvs.sh`` installs.

Each scenario runs in a loopback-only network namespace of its own (DDS discovery multicasts; nothing leaves it)
and a PID namespace, so every process of it (the rclpy robots, the rclpy listener, ``triform fleet up``'s router,
agents, guards and bridges, the rclpy ones in the distro's venv) ends with it. This module is also the square's
entry point inside the namespace: ``python -m tests.simfleet.standins.test_rclpy_interop DISTRO MODEL BACKEND OUT``
writes ``OUT/result.json``; the rclpy links' own scenario is ``rclpy_link_scenario.py``, run by the venv's Python.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("cyclonedds")

from tests.simfleet.standins.ros2env import ROS2_HOME, RosProcess, ros2_python, run_in_namespace

MODULE = "tests.simfleet.standins.test_rclpy_interop"
CMD_VEL = ["TwistStamped", "Twist", "TwistStamped", "Twist"]
"""Jazzy-style (TurtleBot3 2.2.6+) and older robots mixed."""
BACKENDS = {"dds": ["dds"] * 4, "rclpy": ["rclpy"] * 4, "mixed": ["dds", "dds", "rclpy", "rclpy"]}
"""Each robot's backend in a scenario: ``mixed`` drives a Twist and a TwistStamped robot through each in one run."""


def scenario(distro: str, model: str, out: Path, backend: str = "dds") -> dict[str, Any]:
    """The square from a line, driven through ``backend`` (``dds``, ``rclpy``: bridges and guards in the distro's
    venv, or ``mixed``: two robots each, :data:`BACKENDS`) against 4 rclpy robots, with a rclpy listener.

    Waffle Pi robots under the fleet's own limits, or Burgers under only the model's (the fleet file's
    ``v_max``/``w_max`` cleared). Only the ``dds`` link logs its commands (``options.command_log``)."""
    import yaml

    from agent.fleetfile import load_fleet
    from bridge.ddsconfig import unused_domain_id
    from simfleet.errors import FleetError
    from simfleet.launch.cli import fleet_up
    from simfleet.standins.cli import stand_in_specs

    python = ros2_python(distro)
    assert python is not None
    # Cyclone's defaults inside the namespace: multicast discovery on lo, as Fast DDS's defaults expect.
    os.environ.pop("CYCLONEDDS_URI", None)
    domain = unused_domain_id()
    fleet = load_fleet("exp1-square-line")
    data = fleet.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = fleet.formation.to_spec()
    for r, kind, link in zip(data["robots"], CMD_VEL, BACKENDS[backend], strict=True):
        r.update(ros_domain_id=domain, cmd_vel=kind, model=model, backend=link)
        if link == "dds":
            r.setdefault("options", {})["command_log"] = str(out / "commands" / f"{r['name']}.jsonl")
    if model == "burger":
        data["control"].update(v_max=None, w_max=None)
    (out / "commands").mkdir(parents=True, exist_ok=True)
    path = out / "square-rclpy.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    fleet = load_fleet(str(path))
    specs = stand_in_specs(fleet)
    t0 = time.monotonic()
    robots = RosProcess(python, "robots", specs, out / "robots.json", out / "robots.log")
    listener = RosProcess(python, "listen", specs, out / "listener.json", out / "listener.log")
    t_ros = time.monotonic()
    summary: dict[str, Any] | None = None
    error = None
    try:
        ros_python = str(python) if "rclpy" in BACKENDS[backend] else None
        summary = fleet_up(
            str(path), out / "run", robots="fleet", progress=False, timeout_s=120.0, ros_python=ros_python
        )
    except FleetError as exc:
        error = str(exc)
    finally:
        t_fleet = time.monotonic()
        heard = listener.stop()
        robot_report = robots.stop()
    phases = {"ros_nodes_s": t_ros - t0, "fleet_up_s": t_fleet - t_ros, "stop_s": time.monotonic() - t_fleet}
    logs = {
        name: [json.loads(line) for line in (out / "commands" / f"{name}.jsonl").read_text().splitlines()]
        for name in fleet.robot_names
        if fleet.robot(name).backend == "dds"
    }
    return {"domain": domain, "summary": summary, "error": error, "robots": robot_report, "heard": heard["heard"],
            "bridge_commands": logs, "fleet_file": str(path), "phases": phases,
            "backends": {n: fleet.robot(n).backend for n in fleet.robot_names},
            "bridges": bridge_reports(out / "run")}  # fmt: skip


def bridge_reports(run: Path) -> dict[str, Any]:
    """Each bridge's state and odom -> cmd_vel latency (s) from its report in ``fleet up``'s run folder."""
    out = {}
    for f in sorted((run / "reports").glob("bridge-*.json")):
        r = json.loads(f.read_text())
        out[r["robot"]] = {"latency_s": {k: r["latency_s"][k] for k in ("p50", "p99", "n")},
                           "link": r["link"], "cmd_vel_refusal": r["cmd_vel_refusal"]}  # fmt: skip
    return out


ONE_COMMAND = {"tb3_0": (0.1, 0.5), "tb3_1": (0.5, -3.5)}
"""Sent once each: within the Waffle Pi's limits, and above the Burger's (0.22 m/s, 2.84 rad/s)."""


def standin_scenario(distro: str, out: Path) -> dict[str, Any]:
    """One command to each rclpy robot, then none: what DDS discovery shows of them and what their odometry says."""
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription
    from cyclonedds.core import Policy
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    from bridge import dds_types as msgs
    from bridge.dds import ros_qos
    from bridge.ddsconfig import unused_domain_id, use_fastdds3_compat
    from simfleet.standins.tb3 import StandInSpec
    from tests.loopback import must_happen

    python = ros2_python(distro)
    assert python is not None
    os.environ.pop("CYCLONEDDS_URI", None)
    use_fastdds3_compat()
    domain = unused_domain_id()
    specs = [StandInSpec("tb3_0", domain, "TwistStamped", "waffle_pi"), StandInSpec("tb3_1", domain, "Twist", "burger")]
    robots = RosProcess(python, "robots", specs, out / "robots.json", out / "robots.log")
    p = DomainParticipant(domain)
    subs = BuiltinDataReader(p, BuiltinTopicDcpsSubscription)
    pubs = BuiltinDataReader(p, BuiltinTopicDcpsPublication)
    endpoints: dict[str, dict[str, Any]] = {}

    def endpoint(sample: Any) -> dict[str, Any]:
        qos = sample.qos
        return {"type": sample.type_name, "reliable": isinstance(qos[Policy.Reliability], Policy.Reliability.Reliable),
                "volatile": qos[Policy.Durability] == Policy.Durability.Volatile}  # fmt: skip

    def discovered() -> bool:
        for sample in subs.take(N=256):
            if sample.topic_name.endswith("/cmd_vel"):
                endpoints[sample.topic_name] = endpoint(sample)
        for sample in pubs.take(N=256):
            if sample.topic_name.endswith("/odom"):
                endpoints[sample.topic_name] = endpoint(sample)
        return len(endpoints) == 4

    odometry: dict[str, list[Any]] = {s.name: [] for s in specs}
    links = {}
    try:
        for s in specs:
            cmd_t = Topic(p, f"rt/{s.name}/cmd_vel", msgs.CMD_VEL_TYPES[s.cmd_vel_type], qos=ros_qos())
            odom_t = Topic(p, f"rt/{s.name}/odom", msgs.Odometry, qos=ros_qos())
            links[s.name] = (DataWriter(p, cmd_t, qos=ros_qos()), DataReader(p, odom_t, qos=ros_qos()))

        def poll() -> None:
            for name, (_, reader) in links.items():
                odometry[name] += [m for m in reader.take(N=64) if isinstance(m, msgs.Odometry)]

        must_happen(discovered, what="the rclpy robots' cmd_vel and odom in DDS discovery")
        for name, (writer, _) in links.items():
            must_happen(lambda w=writer: w.get_publication_matched_status().current_count == 1, what=f"{name} matched")
        must_happen(lambda: poll() is None and all(odometry.values()), what="odometry from every robot")
        for s in specs:
            v, w = ONE_COMMAND[s.name]
            twist = msgs.twist_command(v, w)
            links[s.name][0].write(msgs.TwistStamped(twist=twist) if s.cmd_vel_type == "TwistStamped" else twist)
        # The last command is kept for ever: with no second one, the robots drive on (a quarter of a metre of path).
        must_happen(lambda: poll() is None and all(path_m(odometry[n]) > 0.25 for n in odometry), timeout=60.0,
                    what="both robots a quarter of a metre along their paths")  # fmt: skip
    finally:
        report = robots.stop()
    last = {}
    for name, samples in odometry.items():
        m = samples[-1]
        last[name] = {"frame_id": m.header.frame_id, "child_frame_id": m.child_frame_id,
                      "linear_x": m.twist.twist.linear.x, "angular_z": m.twist.twist.angular.z}  # fmt: skip
    return {"endpoints": endpoints, "robots": report["robots"], "odometry": last}


def path_m(odometry: list[Any]) -> float:
    """Length (m) of the path through the positions of ``odometry`` (dds_types.Odometry samples)."""
    points = [(m.pose.pose.position.x, m.pose.pose.position.y) for m in odometry]
    return sum(math.dist(a, b) for a, b in itertools.pairwise(points))


VARIANTS = [
    pytest.param(("jazzy", "waffle_pi", "mixed"), id="jazzy-waffle_pi-mixed"),
    # Open: Cyclone bridges and Fast DDS 3.2 (rclpy) bridges in one domain. The rclpy bridge of the Twist robot
    # logs "Error registering remote type: Inconsistent TypeObject" and receives none of its robot's odometry
    # (two runs of two on 2026-12-23, an AMD EPYC; it passed on the machines before). Each kind alone passes.
    pytest.param(
        ("kilted", "waffle_pi", "mixed"),
        id="kilted-waffle_pi-mixed",
        marks=[pytest.mark.slow, pytest.mark.xfail(reason="Cyclone and Fast DDS 3 bridges together", strict=False)],
    ),
    pytest.param(("jazzy", "waffle_pi", "dds"), id="jazzy-waffle_pi-dds", marks=pytest.mark.slow),
    pytest.param(("kilted", "waffle_pi", "dds"), id="kilted-waffle_pi-dds"),
    pytest.param(("jazzy", "waffle_pi", "rclpy"), id="jazzy-waffle_pi-rclpy", marks=pytest.mark.slow),
    pytest.param(("kilted", "waffle_pi", "rclpy"), id="kilted-waffle_pi-rclpy"),
    pytest.param(("jazzy", "burger", "dds"), id="jazzy-burger", marks=pytest.mark.slow),
    pytest.param(("kilted", "burger", "dds"), id="kilted-burger", marks=pytest.mark.slow),
]
"""Fast DDS 2.14 and 3.2 robots, through the ``dds`` and ``rclpy`` backends: both in one run per distro (what CI
runs), each alone, and the Burger runs (model limits only) as the long variants."""


def require_ros2(distro: str, bridge: bool = False) -> Path:
    """The distro's venv Python, or skip (fail on CI, where ``.ci/run`` installs them) saying it is missing."""
    python = ros2_python(distro, bridge=bridge)
    if python is None:
        missing = f"no {distro} rclpy venv under {ROS2_HOME} (make it with scripts/ros2-venvs.sh)"
        if os.environ.get("TRIFORM_REQUIRE_ROS2"):  # CI (.ci/run) installs them: missing there is a failure
            pytest.fail(missing)
        pytest.skip(missing)
    return python


@pytest.fixture(scope="module", params=VARIANTS)
def square(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, Any]]:
    distro, model, backend = request.param
    require_ros2(distro, bridge="rclpy" in BACKENDS[backend])
    out = tmp_path_factory.mktemp(f"rclpy-{distro}-{model}-{backend}")
    return f"{distro} ({backend})", run_in_namespace(sys.executable, MODULE, distro, model, backend, out=out)


@pytest.mark.multiprocess
def test_square_forms_against_rclpy_turtlebots(square: tuple[str, dict[str, Any]]) -> None:
    from agent.fleetfile import load_fleet
    from agent.kinematics import control_point
    from agent.metrics import shape_error, shape_tolerance

    distro, result = square
    assert result["error"] is None, f"{distro}: {result['error']}"
    summary = result["summary"]
    assert summary["converged"], summary["outcome"]
    fleet = load_fleet(result["fleet_file"])
    robots = result["robots"]["robots"]
    assert result["robots"]["errors"] == []
    truth = [robots[n]["world_pose"] for n in fleet.robot_names]
    import numpy as np

    targets = fleet.formation.targets
    true_error = float(shape_error(control_point(np.array(truth), fleet.spec.control.L), targets))
    assert true_error < shape_tolerance(targets), f"the rclpy robots' own poses are {true_error:.3f} m off the square"
    for name in fleet.robot_names:
        v_max, w_max = fleet.limits(name)
        r = robots[name]
        assert r["commands"] > 100, f"{name} got {r['commands']} commands"
        assert r["over_limit"] == 0
        assert r["max_abs_linear"] <= v_max + 1e-12 and r["max_abs_angular"] <= w_max + 1e-12
        assert r["last_command"] == [0.0, 0.0], f"{name} was left moving at {r['last_command']}"


@pytest.mark.multiprocess
def test_the_rclpy_bridge_is_a_node_of_the_robots_graph(square: tuple[str, dict[str, Any]]) -> None:
    """Each robot saw, in its own ROS graph, the bridge's node in its namespace publishing its cmd_vel in its type,
    and no other publisher but its guard's (seen under load: the same endpoint, for a moment, before its node was
    known); the
    bridges ended driving, with no refusal and an odom -> cmd_vel latency they measured."""
    distro, result = square
    rclpy_robots = [(n, kind) for (n, b), kind in zip(result["backends"].items(), CMD_VEL, strict=True) if b == "rclpy"]
    if not rclpy_robots:
        pytest.skip("no robot on the rclpy backend in this run")
    assert result["error"] is None, f"{distro}: {result['error']}"
    for name, kind in rclpy_robots:
        seen = [tuple(p) for p in result["robots"]["robots"][name]["cmd_vel_publishers"]]
        bridge_pub = (f"/{name}", "triform_bridge", f"geometry_msgs/msg/{kind}")
        # An endpoint DDS discovered before the node information that names it is, for that while, unknown's.
        unknown = ("_NODE_NAMESPACE_UNKNOWN_", "_NODE_NAME_UNKNOWN_", f"geometry_msgs/msg/{kind}")
        # The guard publishes too while it holds the robot (a bridge slower to come up than timeouts.command_s)
        guard_pub = (f"/{name}", "triform_guard", f"geometry_msgs/msg/{kind}")
        assert bridge_pub in seen and set(seen) <= {bridge_pub, guard_pub, unknown}, f"{name} saw {seen}"
        bridge = result["bridges"][name]
        assert bridge["cmd_vel_refusal"] is None
        assert bridge["link"]["cmd_refused"] == 0 and bridge["link"]["odom_malformed"] == 0
        assert bridge["link"]["cmd_sent"] > 100 and bridge["latency_s"]["n"] > 0


@pytest.mark.multiprocess
@pytest.mark.parametrize("distro", ["jazzy", pytest.param("kilted", marks=pytest.mark.slow)])
def test_the_rclpy_link_refuses_a_robot_of_another_cmd_vel_type(distro: str, tmp_path: Path) -> None:
    """A Twist robot configured TwistStamped and the reverse: never driven, the reason in the link's status (what
    the bridge's status shows); a ``cmd_vel: auto`` link drives a Twist robot in its type, within the limits."""
    python = require_ros2(distro, bridge=True)
    result = run_in_namespace(str(python), "tests.simfleet.standins.rclpy_link_scenario", out=tmp_path)
    robots = result["robots"]
    assert result["errors"] == [] and result["closed"]
    for name in ("tb3_0", "tb3_1"):
        assert robots[name]["commands"] == 0 and robots[name]["world_pose"] == [0.0, 0.0, 0.0]
        assert result["stats"][name]["cmd_sent"] == 0 and result["stats"][name]["cmd_refused"] == 20
        assert result["refusals"][name] is not None
    auto = robots["tb3_2"]
    assert result["refusals"]["tb3_2"] is None
    assert (auto["commands"], auto["over_limit"], auto["last_command"]) == (3, 0, [0.0, 0.0])
    assert (auto["max_abs_linear"], auto["max_abs_angular"]) == (0.26, 1.82)
    assert result["stats"]["tb3_2"] | {"odom_received": 0} == {
        "cmd_sent": 3, "cmd_nonfinite": 1, "cmd_clamped": 1, "cmd_after_close": 0, "odom_received": 0,
        "odom_malformed": 0, "odom_unhandled": 0, "cmd_refused": 0, "odom_wrong_frame": 0,
        "pose_received": 0, "pose_malformed": 0, "pose_wrong_frame": 0}  # fmt: skip
    assert result["stats"]["tb3_3"]["pose_received"] == len(result["poses"]) >= 3
    assert result["stats"]["tb3_3"]["pose_wrong_frame"] >= 3 and result["stats"]["tb3_3"]["pose_malformed"] == 0
    assert {tuple(p) for p in result["poses"]} == {(1.5, -0.5, 0.0, "map")}
    assert result["graph"]["tb3_2"] == "/tb3_2/triform_bridge"  # (the robot's view of it: the square's test)
    refusal = "the robot subscribes cmd_vel as Twist but the fleet file says TwistStamped (set cmd_vel: Twist or auto)"
    assert f"{refusal}: its bridge refuses to drive it" in result["doctor"]["tb3_0"]
    assert not any("cmd_vel" in p or "odometry" in p for p in result["doctor"]["tb3_2"]), result["doctor"]["tb3_2"]


@pytest.mark.multiprocess
def test_a_ros2_node_hears_exactly_what_the_bridges_sent(square: tuple[str, dict[str, Any]]) -> None:
    """Decoded content, not bytes (rclpy's CDR pads arbitrarily). Nothing was heard that was not sent, and in the
    order sent; from some point on, every command the bridge logged, with the same stamp and velocities. Before
    that point the listener may miss some: samples written while DDS discovery has not yet matched the bridge's
    writer with the listener (a volatile writer keeps nothing for readers it does not know yet; seen: up to 1.7 s
    of the bridge's first zeros, once the first driving command). That start-up window must be under a quarter
    of the run's commands."""
    distro, result = square
    assert result["error"] is None, f"{distro}: {result['error']}"
    if not result["bridge_commands"]:
        pytest.skip("only the dds link logs its commands with the source timestamps it sets (rclpy cannot set them)")
    for name, sent in result["bridge_commands"].items():
        heard = result["heard"][name]
        expected = []
        for c in sent:
            entry = {"source_stamp_ns": c["stamp_ns"], "linear": [c["linear_x"], 0.0, 0.0],
                     "angular": [0.0, 0.0, c["angular_z"]]}  # fmt: skip
            if "frame_id" in c:
                entry.update(stamp_ns=c["stamp_ns"], frame_id=c["frame_id"])
            expected.append(entry)
        position = {e["source_stamp_ns"]: i for i, e in enumerate(expected)}
        at = [position.get(h["source_stamp_ns"]) for h in heard]
        assert None not in at, f"{name}: heard commands the bridge never sent"
        assert all(heard[j] == expected[i] for j, i in enumerate(at)), f"{name}: heard other content than was sent"
        assert at == sorted(set(at)), f"{name}: heard out of order or twice"
        k = len(expected)  # the start of the longest run of expected heard to the end without a gap
        while k > 0 and len(at) >= len(expected) - k + 1 and at[-(len(expected) - k + 1)] == k - 1:
            k -= 1
        assert heard[len(heard) - (len(expected) - k) :] == expected[k:]
        assert k < len(expected) / 4, f"{name}: the first {k} of {len(expected)} commands were not all heard"
        assert expected[-1]["linear"] == [0.0] * 3 and expected[-1]["angular"] == [0.0] * 3  # the bridge's last: zero


@pytest.mark.multiprocess
@pytest.mark.parametrize("distro", ["jazzy", "kilted"])
def test_the_rclpy_turtlebot_looks_and_acts_like_turtlebot3_node(distro: str, tmp_path: Path) -> None:
    from agent.defaults import ROBOT_MODELS

    require_ros2(distro)
    result = run_in_namespace(sys.executable, MODULE, "standin", distro, out=tmp_path)
    types = {"tb3_0": "geometry_msgs::msg::dds_::TwistStamped_", "tb3_1": "geometry_msgs::msg::dds_::Twist_"}
    for name, cmd_type in types.items():
        tb3 = {"reliable": True, "volatile": True}  # (history depth is the endpoint's own: not sent in discovery)
        assert result["endpoints"][f"rt/{name}/cmd_vel"] == {"type": cmd_type, **tb3}
        assert result["endpoints"][f"rt/{name}/odom"] == {"type": "nav_msgs::msg::dds_::Odometry_", **tb3}
        odom = result["odometry"][name]
        assert (odom["frame_id"], odom["child_frame_id"]) == (f"{name}/odom", f"{name}/base_footprint")
        robot = result["robots"][name]
        assert robot["commands"] == 1  # one command, kept: the robot drove on without another
        assert robot["last_command"] == list(ONE_COMMAND[name])
    assert (result["odometry"]["tb3_0"]["linear_x"], result["odometry"]["tb3_0"]["angular_z"]) == (0.1, 0.5)
    burger = ROBOT_MODELS["burger"]
    assert (result["odometry"]["tb3_1"]["linear_x"], result["odometry"]["tb3_1"]["angular_z"]) == (
        burger.v_max, -burger.w_max)  # fmt: skip
    assert result["robots"]["tb3_1"]["over_limit"] == 1


if __name__ == "__main__":
    out_arg = Path(sys.argv[-1])
    if sys.argv[1] == "standin":
        result_json = standin_scenario(sys.argv[2], out_arg)
    else:
        result_json = scenario(sys.argv[1], sys.argv[2], out_arg, backend=sys.argv[3])
    (out_arg / "result.json").write_text(json.dumps(result_json))
