"""Moving the formation: a virtual leader every agent follows through a feed-forward velocity.

The leader starts at the first waypoint at ``t = 0`` and moves along the polyline of waypoints at a constant
``speed_mps`` (m/s), then stops at the last one. Every agent adds the leader's velocity to its law's command; the
law acts on relative vectors only, so a common velocity moves the shape without changing it (its gradients sum to
zero over the fleet), and the fleet's centroid follows the leader. What can bend the shape while it moves is what
is not common to all: velocity limits, a unicycle turning at a corner, the safety filter, stale data.

A control loop holds one velocity over a step, so :meth:`Reference.step_velocity` gives the leader's mean
velocity over ``[t, t + dt]``: held over every step, the fleet's displacement equals the leader's at every step
boundary, corners included. Pure numpy; times in seconds, positions in metres in the fleet's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.types import FloatArray


@dataclass(frozen=True)
class Reference:
    """A waypoint path (K, 2) m, K >= 2, walked at ``speed_mps`` (m/s) from ``start_s`` (s; still before)."""

    waypoints: FloatArray
    speed_mps: float
    start_s: float = 0.0

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2 or not np.isfinite(w).all():
            raise ValueError("waypoints must be a finite (K, 2) array with K >= 2")
        if not (np.isfinite(self.speed_mps) and self.speed_mps > 0.0):
            raise ValueError("speed_mps must be finite and positive")
        if not (np.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ValueError("start_s must be finite and not negative")
        object.__setattr__(self, "waypoints", w)

    @classmethod
    def constant(cls, velocity_mps: FloatArray, duration_s: float, start_s: float = 0.0) -> Reference:
        """A constant velocity (2,) m/s for ``duration_s`` seconds from ``start_s``, then still."""
        v = np.asarray(velocity_mps, dtype=np.float64)
        speed = float(np.hypot(v[0], v[1]))
        return cls(np.array([[0.0, 0.0], v * duration_s]), speed, start_s)

    @property
    def arc_m(self) -> FloatArray:
        """Arc length (K,) m at each waypoint from the first."""
        seg = np.hypot(*np.diff(self.waypoints, axis=0).T)
        out: FloatArray = np.concatenate(([0.0], np.cumsum(seg)))
        return out

    @property
    def length_m(self) -> float:
        return float(self.arc_m[-1])

    @property
    def duration_s(self) -> float:
        """Time (s) the leader takes from the first waypoint to the last."""
        return self.length_m / self.speed_mps

    @property
    def end_s(self) -> float:
        """Time (s) the leader reaches the last waypoint."""
        return self.start_s + self.duration_s

    def position(self, t_s: FloatArray | float) -> FloatArray:
        """The leader's position (..., 2) m at times ``t_s`` (clamped to the path: still before 0 and at the end)."""
        s = np.clip((np.asarray(t_s, dtype=np.float64) - self.start_s) * self.speed_mps, 0.0, self.length_m)
        arc = self.arc_m
        x = np.interp(s, arc, self.waypoints[:, 0])
        y = np.interp(s, arc, self.waypoints[:, 1])
        out: FloatArray = np.stack((x, y), axis=-1)
        return out

    def displacement(self, t_s: FloatArray | float) -> FloatArray:
        """Where the leader is (..., 2) m relative to where it started."""
        out: FloatArray = self.position(t_s) - self.waypoints[0]
        return out

    def step_velocity(self, t_s: float, dt_s: float) -> FloatArray:
        """The leader's mean velocity (2,) m/s over ``[t_s, t_s + dt_s]``: the velocity to hold over that step."""
        out: FloatArray = (self.position(t_s + dt_s) - self.position(t_s)) / dt_s
        return out
