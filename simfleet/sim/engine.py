"""One scenario in one process: holonomic or unicycle robots under the proposed law or the baseline.

The pair term diverges as a connected pair approaches ``delta``, so a fixed-step Euler run blows up
from ordinary starts. This integrator takes classical RK4 substeps inside each output step ``dt``,
each substep bounded three ways: by the field's stiffness near the barrier (``h * lambda <= 1.5``,
inside RK4's stability interval), by the barrier gap (no pair can close more than a fifth of its
gap to ``delta`` in one substep), and, for unicycles, by the turn rate (at most 0.1 rad per
substep). A substep that still lands outside the domain is retried at half the size; a run whose
step would have to shrink below ``1e-9`` s stops and says it left the domain.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rich.progress import Progress

from agent.baseline import conventional_field, relabel
from agent.kinematics import control_point, unicycle_command
from agent.law import (
    FieldPlan,
    area_stiffness,
    fleet_field,
    min_edge_gap,
    pair_coefficient_from_sinh,
    pair_distance,
    pair_sinh,
    pair_stiffness,
    plan,
)
from agent.types import FloatArray, IntArray
from simfleet.sim.summary import Summary, summarize
from simfleet.world.scenario import Scenario

MIN_SUBSTEP_S = 1e-9
STIFF_LIMIT = 1.5
GAP_FRACTION = 0.2
MAX_TURN_RAD = 0.1


@dataclass
class SimResult:
    """A run sampled every ``dt``: times (T,), poses (T, N, 3), control points (T, N, 2)."""

    scenario: Scenario
    t: FloatArray
    pose: FloatArray
    points: FloatArray
    slot_of: IntArray
    left_domain: bool = False
    substeps: int = 0
    relabelings: int = 0
    notes: list[str] = field(default_factory=list)


def stiffness(p: FloatArray, fp: FieldPlan) -> float:
    """Upper estimate (1/s) of the field Jacobian's largest eigenvalue magnitude at ``p`` (N, 2):
    per agent, :func:`agent.law.pair_stiffness` over its pairs plus :func:`agent.law.area_stiffness`
    over its triplet rotations."""
    g = fp.graph
    l_pair = p[fp.pair_src] - p[fp.pair_dst]
    d = pair_distance(l_pair[:, 0], l_pair[:, 1])
    s = pair_sinh(d, fp.pair_k, g.delta)
    w = pair_coefficient_from_sinh(s, d, fp.pair_k, fp.pair_alpha)
    lam = fp.pair_scatter @ pair_stiffness(s, w, fp.pair_k, fp.pair_alpha)
    if fp.use_area and fp.rot_i.size:
        l_jk = p[fp.rot_j] - p[fp.rot_k]
        lam = lam + fp.rot_scatter @ area_stiffness(l_jk[:, 0], l_jk[:, 1], fp.rot_gain)
    return float(lam.max())


class _Dynamics:
    """The closed loop of one scenario: state derivative and step bounds."""

    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        graph = sc.formation.law_graph()
        self.conventional = sc.method == "conventional"
        self.fp = plan(graph, use_area=not self.conventional)
        self.unicycle = sc.robot.model == "unicycle"
        self.L = sc.robot.L if self.unicycle else 0.0
        self.slot_of = np.arange(graph.n_agents, dtype=np.int64)

    def points(self, state: FloatArray) -> FloatArray:
        return control_point(state, self.L) if self.unicycle else state[:, :2]

    def field(self, p: FloatArray) -> FloatArray:
        if self.conventional:
            return conventional_field(p, self.fp, self.slot_of)
        return fleet_field(p, self.fp)

    def deriv(self, state: FloatArray) -> FloatArray:
        u = self.field(self.points(state))
        if not self.unicycle:
            return np.column_stack((u, np.zeros(len(u))))
        th = state[:, 2]
        v, w = unicycle_command(u, th, self.L, self.sc.robot.v_max, self.sc.robot.w_max)
        return np.column_stack((v * np.cos(th), v * np.sin(th), w))

    def slot_points(self, state: FloatArray) -> FloatArray:
        """Control points in slot order: the baseline's edges join slots, not agents."""
        p = self.points(state)
        return p[np.argsort(self.slot_of)] if self.conventional else p

    def gap(self, state: FloatArray) -> float:
        return float(min_edge_gap(self.slot_points(state), self.fp.graph))

    def max_step(self, state: FloatArray, d0: FloatArray) -> float:
        lam = stiffness(self.slot_points(state), self.fp)
        speed = float(np.hypot(d0[:, 0], d0[:, 1]).max()) + 1e-12
        if self.unicycle:
            speed += self.L * float(np.abs(d0[:, 2]).max())
        h = min(STIFF_LIMIT / lam, GAP_FRACTION * self.gap(state) / (2.0 * speed))
        if self.unicycle:
            h = min(h, MAX_TURN_RAD / (float(np.abs(d0[:, 2]).max()) + 1e-12))
        return h


def _rk4(dyn: _Dynamics, s: FloatArray, d0: FloatArray, h: float) -> FloatArray:
    k2 = dyn.deriv(s + 0.5 * h * d0)
    k3 = dyn.deriv(s + 0.5 * h * k2)
    k4 = dyn.deriv(s + h * k3)
    out: FloatArray = s + (h / 6.0) * (d0 + 2.0 * k2 + 2.0 * k3 + k4)
    return out


def run_scenario(sc: Scenario, progress: Callable[[float], None] | None = None) -> SimResult:
    """Integrate ``sc`` for its duration; deterministic (no randomness after the start is built)."""
    dyn = _Dynamics(sc)
    n_out = round(sc.duration / sc.dt)
    state = sc.start_pose.copy()
    poses = np.empty((n_out + 1, sc.formation.n_agents, 3))
    poses[0] = state
    t: FloatArray = np.arange(n_out + 1, dtype=np.float64) * sc.dt
    relabel_every = max(1, round(sc.baseline.relabel_period / sc.dt))
    do_relabel = dyn.conventional and sc.baseline.relabel
    substeps = relabelings = 0
    left = False
    last = n_out
    for step in range(n_out):
        if do_relabel and step % relabel_every == 0:
            new = relabel(dyn.points(state), sc.formation.targets)
            relabelings += int(not np.array_equal(new, dyn.slot_of))
            dyn.slot_of = new
        remaining = sc.dt
        while remaining > 1e-15:
            d0 = dyn.deriv(state)
            h = min(remaining, dyn.max_step(state, d0))
            while True:
                cand = _rk4(dyn, state, d0, h)
                if np.isfinite(cand).all() and dyn.gap(cand) > 0.0:
                    break
                h *= 0.5
                if h < MIN_SUBSTEP_S:
                    left = True
                    break
            if left:
                break
            state = cand
            remaining -= h
            substeps += 1
        if left:
            last = step
            break
        poses[step + 1] = state
        if progress is not None:
            progress(float(t[step + 1]))
    if sc.robot.model == "unicycle":
        poses[:, :, 2] = np.arctan2(np.sin(poses[:, :, 2]), np.cos(poses[:, :, 2]))
    poses = poses[: last + 1]
    res = SimResult(
        scenario=sc,
        t=t[: last + 1],
        pose=poses,
        points=dyn.points(poses.reshape(-1, 3)).reshape(last + 1, -1, 2) if dyn.unicycle else poses[..., :2],
        slot_of=dyn.slot_of,
        left_domain=left,
        substeps=substeps,
        relabelings=relabelings,
    )
    if left:
        res.notes.append(f"left the law's domain at t = {t[last]:.3f} s (a connected pair reached delta)")
    return res


def summarize_run(res: SimResult, **extra: Any) -> Summary:
    """The ``summary.json`` of a run, with its scenario's tolerance and the integrator's counts."""
    sc = res.scenario
    return summarize(
        scenario=sc.name,
        method=sc.method,
        robot_model=sc.robot.model,
        formation=sc.formation,
        t=res.t,
        points=res.points,
        tolerance=sc.shape_tolerance,
        left_domain=res.left_domain,
        substeps=res.substeps,
        relabelings=res.relabelings,
        **extra,
    )


def run_with_progress(sc: Scenario, show: bool = True) -> SimResult:
    """:func:`run_scenario` with a rich progress bar over simulated time."""
    if not show:
        return run_scenario(sc)
    with Progress(transient=True) as bar:
        task = bar.add_task(f"{sc.name} ({sc.method})", total=sc.duration)
        return run_scenario(sc, lambda now: bar.update(task, completed=now))
