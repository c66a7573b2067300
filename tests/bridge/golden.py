"""Golden CDR bytes of the ROS 2 messages a TurtleBot3 exchanges (little-endian XCDR1, 4-byte header).

Written out field by field from the ROS 2 message layouts, not computed by the code under test.
"""

from __future__ import annotations

from typing import Any

TWIST_HEX = (
    "00010000"  # encapsulation: CDR little-endian
    "9a9999999999c93f"  # linear.x 0.2
    "0000000000000000"  # linear.y
    "0000000000000000"  # linear.z
    "0000000000000000"  # angular.x
    "0000000000000000"  # angular.y
    "000000000000e0bf"  # angular.z -0.5
)
"""geometry_msgs/msg/Twist (0.2 m/s, -0.5 rad/s)."""

TWIST_STAMPED_HEX = (
    "00010000"  # encapsulation
    "0c000000"  # header.stamp.sec 12
    "2d010000"  # header.stamp.nanosec 301
    "0a000000"  # frame_id length 10
    "626173655f6c696e6b00"  # "base_link" + NUL
    "0000"  # padding to 8
    "9a9999999999c93f"  # twist.linear.x 0.2
    "0000000000000000"
    "0000000000000000"
    "0000000000000000"
    "0000000000000000"
    "000000000000e0bf"  # twist.angular.z -0.5
)
"""geometry_msgs/msg/TwistStamped (stamp 12 s 301 ns, frame base_link; 0.2 m/s, -0.5 rad/s)."""

COVARIANCE_HEX = "00" * 288
"""A float64[36] of zeros."""

ODOMETRY_HEX = "".join(
    [
        "00010000",  # encapsulation
        "03000000",  # header.stamp.sec 3
        "07000000",  # header.stamp.nanosec 7
        "0b000000",  # frame_id length 11
        "7462335f302f6f646f6d00",  # "tb3_0/odom" + NUL
        "00",  # padding to 4
        "15000000",  # child_frame_id length 21
        "7462335f302f626173655f666f6f747072696e7400",  # "tb3_0/base_footprint" + NUL
        "00000000000000",  # padding to 8
        "000000000000f83f",  # pose.position.x 1.5
        "000000000000d0bf",  # pose.position.y -0.25
        "0000000000000000",  # pose.position.z
        "0000000000000000",  # orientation.x
        "0000000000000000",  # orientation.y
        "0000000000000000",  # orientation.z
        "000000000000f03f",  # orientation.w 1
        COVARIANCE_HEX,  # pose.covariance
        "9a9999999999b93f",  # twist.linear.x 0.1
        "0000000000000000",
        "0000000000000000",
        "0000000000000000",
        "0000000000000000",
        "9a9999999999c9bf",  # twist.angular.z -0.2
        COVARIANCE_HEX,  # twist.covariance
    ]
)
"""nav_msgs/msg/Odometry as turtlebot3_node in namespace tb3_0 sends it: at (1.5, -0.25), yaw 0, 0.1 m/s, -0.2 rad/s."""

ODOMETRY_FIELDS: dict[str, Any] = {
    "x": 1.5,
    "y": -0.25,
    "yaw": 0.0,
    "linear_x": 0.1,
    "angular_z": -0.2,
    "stamp_ns": 3_000_000_007,
    "frame_id": "tb3_0/odom",
    "child_frame_id": "tb3_0/base_footprint",
}
