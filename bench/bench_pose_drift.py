"""Formation error after holding with drifting odometry, with each robot placed by its odometry vs by a map pose.

The fleet (default ``exp1-square-line``) forms and then holds for ``--hold`` simulated seconds (default 600: ten
minutes), in simulated time, faster than real time: each robot is a :class:`simfleet.world.robots.SimRobot` whose
odometry drifts (wheel-scale error and heading bias rate, different for each robot: robot ``i`` gets
``1 + e * SCALE_SIGNS[i]`` and ``b * BIAS_SIGNS[i]`` for ``--wheel-scale-error e`` and ``--heading-bias b``), and the
fleet's law (:func:`agent.law.fleet_field`, what every agent computes from its neighbours) drives it at the agents'
rate through :func:`agent.kinematics.unicycle_command` at the robots' limits. Each robot's pose as its bridge sees it
is either

- ``odometry``: its odometry placed at its start pose (:class:`bridge.tb3.Placement`), or
- ``map``: its odometry re-anchored on each map pose (ground truth plus ``--map-noise`` m of noise, every step, as
  :meth:`bridge.tb3.Tb3Bridge.on_pose` does with AMCL's ``amcl_pose``),

and the shape error (:func:`agent.metrics.shape_error`, m) is measured on the robots' *true* control points. No
processes, no network: the law, the drift model and the bridge's placement only.

    .venv/bin/python bench/bench_pose_drift.py --out runs/bench-pose-drift.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.fleetfile import Fleet, load_fleet
from agent.kinematics import control_point, unicycle_command
from agent.law import fleet_field, plan
from agent.metrics import shape_error, shape_tolerance
from agent.sources import DriftSpec
from bridge.tb3 import Placement
from simfleet.world.robots import SimRobot

SCALE_SIGNS = (1.0, -1.0, 0.5, -0.5)
BIAS_SIGNS = (1.0, -0.5, -1.0, 0.5)


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def run(fleet: Fleet, mode: str, form_s: float, hold_s: float, e: float, b: float, noise: float) -> dict[str, Any]:
    """Form for ``form_s`` s, then hold ``hold_s`` s; the shape errors (m) of the true control points."""
    clock = Clock()
    robots = []
    for i, r in enumerate(fleet.spec.robots):
        v_max, w_max = fleet.limits(r.name)
        drift = DriftSpec(wheel_scale=1.0 + e * SCALE_SIGNS[i % 4], heading_bias_rad_s=b * BIAS_SIGNS[i % 4],
                          map_noise_m=noise)  # fmt: skip
        start = (float(r.start[0]), float(r.start[1]), float(r.start[2]))
        robots.append(SimRobot(r.name, r.cmd_vel_guess, v_max, w_max, clock, start=start, drift=drift, seed=i))
    limits = [fleet.limits(n) for n in fleet.robot_names]
    placements = [Placement(*r.start) for r in robots]
    fp = plan(fleet.formation.law_graph())
    L, dt = fleet.spec.control.L, 1.0 / fleet.spec.rates.agent_hz
    targets = fleet.formation.targets
    steps_form, steps_hold = round(form_s / dt), round(hold_s / dt)
    errors = []
    for step in range(steps_form + steps_hold):
        est = []
        for i, robot in enumerate(robots):
            o = robot.odometry(0)
            if mode == "map":
                placements[i] = Placement.anchored((o.x, o.y, o.yaw), robot.map_pose())
            est.append(placements[i].to_fleet(o.x, o.y, o.yaw))
        pose = np.array(est)
        u = fleet_field(control_point(pose, L), fp)
        for i, robot in enumerate(robots):
            v, w = unicycle_command(u[i], np.array(pose[i, 2]), L, *limits[i])
            robot.v, robot.w = float(v), float(w)
        clock.t += dt
        if step >= steps_form:
            truth = np.array([robot.world_pose() for robot in robots])
            errors.append(float(shape_error(control_point(truth, L), targets)))
    err = np.array(errors)
    last_minute = err[-round(60 / dt) :]
    return {"final_m": float(err[-1]), "max_m": float(err.max()), "mean_last_60s_m": float(last_minute.mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fleet", default="exp1-square-line")
    ap.add_argument("--form", type=float, default=60.0, help="seconds to form before the hold")
    ap.add_argument("--hold", type=float, default=600.0, help="simulated seconds of holding")
    ap.add_argument("--wheel-scale-error", type=float, default=0.02)
    ap.add_argument("--heading-bias", type=float, default=0.001, help="rad/s")
    ap.add_argument("--map-noise", type=float, default=0.01, help="m, per axis")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    fleet = load_fleet(a.fleet)
    out: dict[str, Any] = {
        "fleet": a.fleet, "form_s": a.form, "hold_s": a.hold, "wheel_scale_error": a.wheel_scale_error,
        "heading_bias_rad_s": a.heading_bias, "map_noise_m": a.map_noise,
        "tolerance_m": shape_tolerance(fleet.formation.targets),
    }  # fmt: skip
    for mode in ("odometry", "map"):
        out[mode] = run(fleet, mode, a.form, a.hold, a.wheel_scale_error, a.heading_bias, a.map_noise)
        r = out[mode]
        print(
            f"{mode:8s}: shape error after {a.hold:g} s holding {r['final_m'] * 1000:.1f} mm "
            f"(max {r['max_m'] * 1000:.1f} mm, mean of the last minute {r['mean_last_60s_m'] * 1000:.1f} mm)"
        )
    print(f"tolerance {out['tolerance_m'] * 1000:.1f} mm")
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
