"""The rclpy backend's links against rclpy TurtleBot3 stand-ins, run by a ROS 2 venv's Python inside a loopback-only
network namespace (``test_rclpy_interop.py`` starts it): ``python -m tests.simfleet.standins.rclpy_link_scenario OUT``
writes ``OUT/result.json``.

- ``tb3_0`` subscribes Twist, its link is configured TwistStamped; ``tb3_1`` the reverse: both must refuse
  (:func:`tests.bridge.refusal.assert_refuses_to_drive`) and the robots receive nothing;
- ``tb3_2`` subscribes Twist and its link has ``cmd_vel: auto``: it drives once it has seen the robot's
  subscription, clamps an over-limit command and sends zero for a non-finite one;
- ``tb3_3`` (no robot) has an amcl pose source: a ROS 2 node here publishes PoseWithCovarianceStamped on
  ``/tb3_3/amcl_pose`` in ``map`` and in ``odom``: the first reach the link's pose handler, the others are counted;
- then ``triform doctor``'s examination of ``tb3_0`` (as TwistStamped) and ``tb3_2`` (auto) through rclpy.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any

from agent.fleetfile import Fleet, build_fleet, load_fleet
from bridge.ddsconfig import unused_domain_id
from bridge.doctor import examine
from bridge.link import LinkSettings, OdometrySample, VelocityCommand, open_link
from bridge.pose import PoseSample, PoseSource
from bridge.rclpy_link import RclpyLink
from simfleet.standins.tb3 import StandInSpec
from tests.bridge.refusal import assert_refuses_to_drive
from tests.loopback import must_happen
from tests.simfleet.standins.ros2env import RosProcess

V_MAX, W_MAX = 0.26, 1.82
"""The Waffle Pi's limits (m/s, rad/s), the links' too."""
REFUSED = {"tb3_0": ("Twist", "TwistStamped"), "tb3_1": ("TwistStamped", "Twist")}
"""Robot -> (the type it subscribes, the type its link is configured with)."""


def link_scenario(out: Path) -> dict[str, Any]:
    os.environ.pop("CYCLONEDDS_URI", None)
    domain = unused_domain_id()
    specs = [StandInSpec(n, domain, theirs, "waffle_pi") for n, (theirs, _) in REFUSED.items()]
    specs.append(StandInSpec("tb3_2", domain, "Twist", "waffle_pi"))
    robots = RosProcess(Path(sys.executable), "robots", specs, out / "robots.json", out / "robots.log")
    links: dict[str, RclpyLink] = {}
    odometry: dict[str, list[OdometrySample]] = {s.name: [] for s in specs}
    try:
        for name, (_, configured) in REFUSED.items():
            links[name] = open_link("rclpy", LinkSettings(  # type: ignore[assignment]
                robot=name, cmd_vel_type=configured, ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX))  # fmt: skip
        auto = open_link("rclpy", LinkSettings(
            robot="tb3_2", cmd_vel_auto=True, ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX))  # fmt: skip
        assert isinstance(auto, RclpyLink)
        links["tb3_2"] = auto
        for name, link in links.items():
            link.set_odometry_handler(odometry[name].append)
        for name, (theirs, configured) in REFUSED.items():
            assert_refuses_to_drive(links[name], theirs, configured, 20, f"{name}'s cmd_vel subscription in the graph")
        must_happen(lambda: auto.sending == "Twist" and auto.matched_subscribers() == 1, what="tb3_2 sending as Twist")
        seen = odometry["tb3_2"]
        auto.send_velocity(VelocityCommand(0.1, 0.5))
        auto.send_velocity(VelocityCommand(1.0, -3.0))
        must_happen(lambda: bool(seen) and (seen[-1].linear_x, seen[-1].angular_z) == (V_MAX, -W_MAX),
                    what="tb3_2 driving at its limits")  # fmt: skip
        auto.send_velocity(VelocityCommand(float("nan"), 0.2))
        must_happen(lambda: (seen[-1].linear_x, seen[-1].angular_z) == (0.0, 0.0), what="tb3_2 stopped")
        must_happen(lambda: all(odometry.values()), what="odometry from every robot")
        posed = open_link("rclpy", LinkSettings(
            robot="tb3_3", ros_domain_id=domain, v_max=V_MAX, w_max=W_MAX, pose=AMCL))  # fmt: skip
        assert isinstance(posed, RclpyLink)
        links["tb3_3"] = posed
        poses: list[PoseSample] = []
        posed.set_pose_handler(poses.append)
        publish_poses(domain, posed, poses)
        refusals = {name: link.stats.cmd_vel_refusal for name, link in links.items()}
        graph = {name: link.graph_name() for name, link in links.items()}
        for link in links.values():  # closed first: a pose still in flight would land after the counters were read
            link.close()
        stats = {name: link.stats.snapshot() for name, link in links.items()}
        taken = list(poses)
        doctor = {r.robot: r.problems for r in examine(doctor_fleet(domain), None, 3.0, robots=["tb3_0", "tb3_2"])}
    finally:
        for link in links.values():
            link.close()
        report = robots.stop()
    closed = all(link.closed for link in links.values())
    return {"stats": stats, "refusals": refusals, "robots": report["robots"], "errors": report["errors"],
            "graph": graph, "closed": closed, "doctor": doctor,
            "poses": [(p.x, p.y, p.yaw, p.frame_id) for p in taken]}  # fmt: skip


AMCL = PoseSource("amcl", "/tb3_3/amcl_pose", "geometry_msgs/msg/PoseWithCovarianceStamped", "map")


def publish_poses(domain: int, link: RclpyLink, poses: list[PoseSample]) -> None:
    """Put map poses (x 1.5, y -0.5, yaw 0) and odom-frame ones on ``AMCL.topic`` until the link has taken three of
    each kind."""
    import rclpy
    from geometry_msgs.msg import PoseWithCovarianceStamped

    context = rclpy.Context()
    rclpy.init(args=[], context=context, domain_id=domain)
    node = rclpy.create_node("amcl_stand_in", context=context)
    try:
        pub = node.create_publisher(PoseWithCovarianceStamped, AMCL.topic, 10)

        def put() -> bool:
            for frame in ("map", "odom"):
                msg = PoseWithCovarianceStamped()
                msg.header.frame_id = frame
                msg.pose.pose.position.x, msg.pose.pose.position.y = 1.5, -0.5
                msg.pose.pose.orientation.w = 1.0
                pub.publish(msg)
            st = link.stats.snapshot()
            return st["pose_received"] >= 3 and st["pose_wrong_frame"] >= 3

        must_happen(put, what="tb3_3's link taking map poses and refusing odom ones")
    finally:
        node.destroy_node()
        context.try_shutdown()


def doctor_fleet(domain: int) -> Fleet:
    """exp1-square-line on the rclpy backend in ``domain``: ``tb3_0`` TwistStamped, ``tb3_2`` auto."""
    fleet = load_fleet("exp1-square-line")
    data = fleet.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = fleet.formation.to_spec()
    for r in data["robots"]:
        r.update(backend="rclpy", ros_domain_id=domain, model="waffle_pi", cmd_vel="TwistStamped")
    data["robots"][2]["cmd_vel"] = "auto"
    return build_fleet(data, fleet.source)


if __name__ == "__main__":
    out_arg = Path(sys.argv[-1])
    (out_arg / "result.json").write_text(json.dumps(link_scenario(out_arg)))
