"""Unicycle kinematics (eq. 1-4): the control-point transform, its inverse, saturation, exact integration.

Used by the simulators and by the bridge, so a simulated TurtleBot3 and a real one are driven alike.
Poses are ``(x, y, theta)`` in m, m, rad; ``L`` (m) is the control point's offset ahead of the axle.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import cast

import numpy as np

from agent.types import FloatArray


def control_point_xy(
    x: FloatArray, y: FloatArray, cos_th: FloatArray, sin_th: FloatArray, L: float
) -> tuple[FloatArray, FloatArray]:
    """Components of the control point (eq. 2) from the pose's; elementwise (compiled kernels use it too)."""
    return x + L * cos_th, y + L * sin_th


def control_point(pose: FloatArray, L: float) -> FloatArray:
    """Control point ``p = (x + L cos th, y + L sin th)`` (eq. 2) of poses (..., 3) -> (..., 2)."""
    th = pose[..., 2]
    return np.stack(control_point_xy(pose[..., 0], pose[..., 1], np.cos(th), np.sin(th), L), axis=-1)


def axle_from_control_point(p: FloatArray, theta: FloatArray, L: float) -> FloatArray:
    """Pose (..., 3) whose control point is ``p`` (..., 2) at heading ``theta`` (...)."""
    return np.stack((p[..., 0] - L * np.cos(theta), p[..., 1] - L * np.sin(theta), theta), axis=-1)


def body_velocity(
    ux: FloatArray, uy: FloatArray, cos_th: FloatArray, sin_th: FloatArray, L: float
) -> tuple[FloatArray, FloatArray]:
    """Unsaturated ``v`` (m/s), ``w`` (rad/s) that move the control point at ``(ux, uy)`` (eq. 4); elementwise."""
    return cos_th * ux + sin_th * uy, (-sin_th * ux + cos_th * uy) / L


def unicycle_command(
    u: FloatArray, theta: FloatArray, L: float, v_max: float | None = None, w_max: float | None = None
) -> tuple[FloatArray, FloatArray]:
    """Linear ``v`` (m/s) and angular ``w`` (rad/s) that move the control point at ``u`` (eq. 4).

    ``v = cos th u_x + sin th u_y``, ``w = (-sin th u_x + cos th u_y) / L``, each then clipped to
    ``|v| <= v_max`` and ``|w| <= w_max`` when given (the paper's saturation for real robots).
    """
    if L == 0.0:
        raise ValueError("L must be non-zero: the control point transform is singular at the axle")
    v, w = body_velocity(u[..., 0], u[..., 1], np.cos(theta), np.sin(theta), L)
    if v_max is not None:
        v = np.clip(v, -v_max, v_max)
    if w_max is not None:
        w = np.clip(w, -w_max, w_max)
    return np.asarray(v), np.asarray(w)


def control_point_velocity_xy(
    v: FloatArray, w: FloatArray, cos_th: FloatArray, sin_th: FloatArray, L: float
) -> tuple[FloatArray, FloatArray]:
    """Components of the control point's velocity (m/s) for commands ``v``, ``w`` (eq. 3); elementwise."""
    return cos_th * v - L * sin_th * w, sin_th * v + L * cos_th * w


def control_point_velocity(v: FloatArray, w: FloatArray, theta: FloatArray, L: float) -> FloatArray:
    """Velocity (..., 2) of the control point for commands ``v``, ``w`` (eq. 3)."""
    return np.stack(control_point_velocity_xy(v, w, np.cos(theta), np.sin(theta), L), axis=-1)


_FloatPair = Callable[[float, float, float, float, float], tuple[float, float]]
_body_velocity_f = cast(_FloatPair, body_velocity)
_control_point_velocity_f = cast(_FloatPair, control_point_velocity_xy)


def saturated_command(
    ux: float, uy: float, cos_th: float, sin_th: float, L: float, v_max: float, w_max: float
) -> tuple[float, float]:
    """A unicycle's ``v`` (m/s), ``w`` (rad/s) for control-point velocity ``(ux, uy)`` (eq. 4), clipped to
    ``|v| <= v_max``, ``|w| <= w_max`` (``inf``: no limit): :func:`unicycle_command` of one robot, on scalars.

    Plain Python: the bridge and the agent run it on Python floats (numpy costs a microsecond a call), and the
    batch kernels compile it."""
    v, w = _body_velocity_f(ux, uy, cos_th, sin_th, L)
    return min(max(v, -v_max), v_max), min(max(w, -w_max), w_max)


def driven_velocity_xy(
    ux: float, uy: float, cos_th: float, sin_th: float, L: float, v_max: float, w_max: float
) -> tuple[float, float]:
    """The control point's velocity (m/s) a unicycle drives for the command ``(ux, uy)``: :func:`saturated_command`,
    then eq. 3; on scalars."""
    v, w = saturated_command(ux, uy, cos_th, sin_th, L, v_max, w_max)
    return _control_point_velocity_f(v, w, cos_th, sin_th, L)


def integrate_unicycle(pose: FloatArray, v: FloatArray, w: FloatArray, dt: float) -> FloatArray:
    """Exact pose after ``dt`` seconds of constant ``v``, ``w`` (an arc, or a line when ``w`` ~ 0)."""
    x, y, th = pose[..., 0], pose[..., 1], pose[..., 2]
    th1 = th + w * dt
    small = np.abs(w * dt) < 1e-9
    w_safe = np.where(small, 1.0, w)
    dx = np.where(small, v * dt * np.cos(th + 0.5 * w * dt), v / w_safe * (np.sin(th1) - np.sin(th)))
    dy = np.where(small, v * dt * np.sin(th + 0.5 * w * dt), -v / w_safe * (np.cos(th1) - np.cos(th)))
    return np.stack((x + dx, y + dy, np.arctan2(np.sin(th1), np.cos(th1))), axis=-1)
