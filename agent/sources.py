"""Per-robot fleet-file settings of where a robot's pose comes from, how its rmw_zenoh speaks, and (simulated robots
only) how its odometry drifts.

``pose``: ``odometry`` (wheel odometry placed at the robot's start pose), ``{source: amcl, topic: amcl_pose}``
(geometry_msgs/PoseWithCovarianceStamped in frame ``map``, nav2's AMCL) or ``{source: mocap, topic: ..., frame:
...}`` (geometry_msgs/PoseStamped in the configured frame). The map or mocap frame is taken to be the fleet frame.
A relative topic is in the robot's namespace (``amcl_pose`` -> ``/tb3_0/amcl_pose``), an absolute one is used as is.
With a map source the robot's odometry still gives heading and motion between two poses, and its freshness; each
pose re-anchors the odometry frame in the fleet frame, and a pose older than ``timeout_s`` stops the robot.
"""

from __future__ import annotations

import re
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

PoseSourceKind = Literal["odometry", "amcl", "mocap"]
POSE_TYPES: dict[str, str] = {
    "amcl": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "mocap": "geometry_msgs/msg/PoseStamped",
}
"""The ROS type each map-frame pose source publishes."""
AMCL_TOPIC, AMCL_FRAME = "amcl_pose", "map"
TOPIC_RE = re.compile(r"^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")
FRAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_/]*$")


class PoseSpec(BaseModel):
    """Where a robot's position comes from (see the module docstring); ``timeout_s`` (s) bounds a pose's age."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    source: PoseSourceKind = "odometry"
    topic: str | None = None
    frame: str | None = None
    timeout_s: float = Field(default=1.0, gt=0.0, le=60.0)

    @model_validator(mode="before")
    @classmethod
    def _short_form(cls, data: Any) -> Any:
        return {"source": data} if isinstance(data, str) else data

    @field_validator("topic")
    @classmethod
    def _topic(cls, v: str | None) -> str | None:
        if v is not None and not TOPIC_RE.match(v):
            raise ValueError(f"{v!r} is not a ROS topic name (like amcl_pose or /mocap/tb3_0)")
        return v

    @field_validator("frame")
    @classmethod
    def _frame(cls, v: str | None) -> str | None:
        if v is not None and not FRAME_RE.match(v):
            raise ValueError(f"{v!r} is not a frame id")
        return v

    @model_validator(mode="after")
    def _complete(self) -> PoseSpec:
        if self.source == "odometry":
            if self.topic is not None or self.frame is not None:
                raise ValueError("pose: odometry takes no topic or frame (it is the robot's odom)")
            return self
        if self.source == "amcl":
            if self.frame not in (None, AMCL_FRAME):
                raise ValueError(f"amcl publishes in frame {AMCL_FRAME}, not {self.frame!r}")
            self.topic, self.frame = self.topic or AMCL_TOPIC, AMCL_FRAME
        missing = [f for f in ("topic", "frame") if getattr(self, f) is None]
        if missing:
            raise ValueError(f"{self.source} needs {' and '.join(missing)} (geometry_msgs/PoseStamped on a topic, in "
                             "the frame it names)")  # fmt: skip
        return self

    @property
    def ros_type(self) -> str | None:
        """The ROS type of the source's topic (``None`` for odometry)."""
        return POSE_TYPES.get(self.source)

    def resolved_topic(self, namespace: str) -> str | None:
        """The fully qualified topic in the robot's namespace (``None`` for odometry)."""
        if self.topic is None:
            return None
        if self.topic.startswith("/"):
            return self.topic
        ns = namespace.strip("/")
        return f"/{ns}/{self.topic}" if ns else f"/{self.topic}"


class RmwZenohSpec(BaseModel):
    """How a robot's rmw_zenoh speaks: the attachment layout it writes (``auto``: learnt from its samples) and
    whether its keys carry type hashes (``none`` on Humble's rmw_zenoh 0.1.x)."""

    model_config = ConfigDict(extra="forbid")
    attachment: Literal["auto", "positional", "labelled"] = "auto"
    type_hash: Literal["rihs01", "none"] = "rihs01"


class DriftSpec(BaseModel):
    """Simulated robots only: odometry integrates ``wheel_scale`` times the true motion and turns ``heading_bias_rad_s``
    (rad/s) more than the robot does; a map pose (ground truth plus ``map_noise_m`` m of noise, per axis) is
    published for robots whose pose source is a map source."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    wheel_scale: float = Field(default=1.0, gt=0.5, lt=1.5)
    heading_bias_rad_s: float = Field(default=0.0, ge=-0.1, le=0.1)
    map_noise_m: float = Field(default=0.005, ge=0.0, le=0.5)
