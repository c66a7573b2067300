"""One scenario in one process: holonomic or unicycle robots under the proposed law or the baseline.

The pair term diverges as a connected pair approaches ``delta``, so a fixed-step Euler run blows up
from ordinary starts. This integrator takes classical RK4 substeps inside each output step ``dt``,
each substep bounded three ways: by the field's stiffness near the barrier (``h * lambda <= 1.5``,
inside RK4's stability interval), by the barrier gap (no pair can close more than a fifth of its
gap to ``delta`` in one substep), and, for unicycles, by the turn rate (at most 0.1 rad per
substep). A substep that still lands outside the domain is retried at half the size; a run whose
step would have to shrink below ``1e-9`` s stops and says it left the domain.

The safety filter (``agent.safety``) is on unless the scenario's ``safety.enabled`` is false. With it on, each
substep is what agents do each tick: every agent takes the law's velocity at the substep's start (saturated for
a unicycle), filters it against every other robot within sensing range, and holds the result for the substep
(:func:`_held_step`): explicit Euler steps of the control points, exact arcs for unicycles, bounded like the
batch simulator's Euler substeps. The filter's discrete-time guarantee then holds at every substep. With it off
the integration is exactly the RK4 above, bit for bit as before the filter existed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rich.progress import Progress

from agent.baseline import conventional_field, relabel
from agent.formation import Formation
from agent.kinematics import control_point, control_point_velocity, integrate_unicycle, unicycle_command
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
from agent.safety import FleetFilter, FleetStep, held_command
from agent.types import FloatArray, IntArray
from simfleet.sim.summary import Summary, clearance_metrics, summarize, version_summary
from simfleet.world.scenario import Scenario

MIN_SUBSTEP_S = 1e-9
STIFF_LIMIT = 1.5
GAP_FRACTION = 0.2
MAX_TURN_RAD = 0.1
EULER_STIFF_LIMIT = 1.0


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
    safety: bool = False
    safety_active_steps: int = 0
    """Agent-steps (agents x output steps) in which the filter changed a nominal velocity."""
    safety_infeasible_steps: int = 0
    """Agent-steps in which the filter's constraints could not all be met (a pair already inside its clearance)."""
    deadlock_escapes: int = 0
    reshaped_at_s: float | None = None
    """When (s) the run switched to the scenario's ``reshape.formation`` (``None``: it did not)."""

    @property
    def final_formation(self) -> Formation:
        """The formation the run ended in."""
        sc = self.scenario
        return sc.reshape_to if self.reshaped_at_s is not None and sc.reshape_to is not None else sc.formation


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
        self.conventional = sc.method == "conventional"
        self.take(sc.formation)
        self.unicycle = sc.robot.model == "unicycle"
        self.L = sc.robot.L if self.unicycle else 0.0
        self.slot_of = np.arange(sc.formation.n_agents, dtype=np.int64)
        self.filter = fleet_filter(sc) if sc.safety.enabled else None
        self.feed_forward = np.zeros(2)
        """The virtual leader's velocity (m/s) held over the current step, added to every agent's command."""

    def take(self, formation: Formation) -> None:
        """Compute in ``formation`` from now on (the start's, or the scenario's reshape)."""
        self.formation = formation
        self.fp = plan(formation.law_graph(), use_area=not self.conventional)

    def points(self, state: FloatArray) -> FloatArray:
        return control_point(state, self.L) if self.unicycle else state[:, :2]

    def field(self, p: FloatArray) -> FloatArray:
        """Every agent's command before the filter: the law's, plus the leader's velocity when the fleet moves."""
        u = conventional_field(p, self.fp, self.slot_of) if self.conventional else fleet_field(p, self.fp)
        out: FloatArray = u + self.feed_forward
        return out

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


def fleet_filter(sc: Scenario) -> FleetFilter:
    """The filter of every agent of ``sc``: the scenario's clearance for every pair, the unicycles' limits."""
    from simfleet.sim.filter import CompiledFleetFilter  # numba, only when the filter is on

    n = sc.formation.n_agents
    r = sc.robot
    unicycle = r.model == "unicycle"
    return CompiledFleetFilter(
        sc.safety.params(n, unicycle),
        np.full((n, n), sc.clearance),
        v_max=r.v_max if unicycle else None,
        lateral_max=r.L * r.w_max if unicycle and r.w_max is not None else None,
    )


def _held_step(dyn: _Dynamics, state: FloatArray, remaining: float) -> tuple[FloatArray, float, FleetStep] | None:
    """One substep with the filter: every agent holds its filtered velocity from the substep's start.

    The nominal velocity is the law's at the start (a unicycle's saturated as eq. 4 saturates it); the filter
    changes it where a barrier binds; each agent then moves its control point by exactly ``h u`` (a unicycle by
    :func:`agent.safety.held_command`). ``h`` is bounded like the batch simulator's Euler substeps: the field's
    stiffness (``h * lambda <= 1``), a fifth of the gap to delta at the applied speeds, 0.1 rad of turn. Returns
    the new state, ``h`` and the filter's step, or ``None`` if a step that lands outside the domain would have to
    shrink below ``1e-9`` s.
    """
    assert dyn.filter is not None
    p0 = dyn.points(state)
    u_nom = dyn.field(p0)
    th = state[:, 2]
    r = dyn.sc.robot
    if dyn.unicycle and (r.v_max is not None or r.w_max is not None):
        v, w = unicycle_command(u_nom, th, dyn.L, r.v_max, r.w_max)
        u_nom = control_point_velocity(v, w, th, dyn.L)
    gap = dyn.gap(state)
    h = min(remaining, EULER_STIFF_LIMIT / stiffness(dyn.slot_points(state), dyn.fp))
    while True:
        fs = dyn.filter.step(p0, u_nom, h, th if dyn.unicycle else None)
        u = fs.u
        h_max = GAP_FRACTION * gap / (2.0 * float(np.hypot(u[:, 0], u[:, 1]).max()) + 1e-12)
        if dyn.unicycle:
            v, w = held_command(u[:, 0], u[:, 1], np.cos(th), np.sin(th), dyn.L, h)
            h_max = min(h_max, MAX_TURN_RAD / (float(np.abs(w).max()) + 1e-12))
        if h > h_max:
            h = 0.9 * h_max
            continue
        if dyn.unicycle:
            new = integrate_unicycle(state, v, w, h)
        else:
            new = state.copy()
            new[:, :2] += h * u
        if np.isfinite(new).all() and dyn.gap(new) > 0.0:
            return new, h, fs
        h *= 0.5
        if h < MIN_SUBSTEP_S:
            return None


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
    n = sc.formation.n_agents
    active_steps = infeasible_steps = escapes = 0
    ref = sc.reference
    reshaped_at: float | None = None
    for step in range(n_out):
        if sc.reshape_to is not None and reshaped_at is None and t[step] >= (sc.reshape_at_s or 0.0) - 1e-12:
            dyn.take(sc.reshape_to)  # every agent at once: the operator's shape reaching all in the same step
            reshaped_at = float(t[step])
        if ref is not None:
            dyn.feed_forward = ref.step_velocity(float(t[step]), sc.dt)
        if do_relabel and step % relabel_every == 0:
            new = relabel(dyn.points(state), dyn.formation.targets)
            relabelings += int(not np.array_equal(new, dyn.slot_of))
            dyn.slot_of = new
        remaining = sc.dt
        active = np.zeros(n, dtype=bool)
        infeasible = np.zeros(n, dtype=bool)
        while remaining > 1e-15:
            if dyn.filter is not None:
                held = _held_step(dyn, state, remaining)
                if held is None:
                    left = True
                    break
                state, h, fs = held
                dyn.filter.commit(fs)
                active |= fs.blocked
                infeasible |= fs.infeasible
                escapes += int(fs.started.sum())
                remaining -= h
                substeps += 1
                continue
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
        active_steps += int(active.sum())
        infeasible_steps += int(infeasible.sum())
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
        safety=dyn.filter is not None,
        safety_active_steps=active_steps,
        safety_infeasible_steps=infeasible_steps,
        deadlock_escapes=escapes,
        reshaped_at_s=reshaped_at,
    )
    if left:
        res.notes.append(f"left the law's domain at t = {t[last]:.3f} s (a connected pair reached delta)")
    return res


def summarize_run(res: SimResult, **extra: Any) -> Summary:
    """The ``summary.json`` of a run, with its scenario's tolerance and the integrator's counts."""
    sc = res.scenario
    r = sc.robot.footprint
    bodies = res.points if r is None else res.pose[..., :2]
    safety = clearance_metrics(res.points, sc.clearance, bodies, sc.formation.delta if r is None else 2.0 * r)
    if res.safety:
        safety |= {
            "safety_active_steps": res.safety_active_steps,
            "safety_infeasible_steps": res.safety_infeasible_steps,
            "deadlock_escapes": res.deadlock_escapes,
        }
    if res.reshaped_at_s is not None:
        final = res.final_formation
        phases = [(0, sc.formation, 0.0), (1, final, res.reshaped_at_s)]
        extra = {
            "reshape": {"version": 1, "at_s": res.reshaped_at_s, "formation": final.name},
            "versions": version_summary(res.t, res.points, phases, sc.shape_tolerance),
            **extra,
        }
    return summarize(
        scenario=sc.name,
        method=sc.method,
        robot_model=sc.robot.model,
        formation=res.final_formation,
        t=res.t,
        points=res.points,
        tolerance=sc.shape_tolerance,
        left_domain=res.left_domain,
        substeps=res.substeps,
        relabelings=res.relabelings,
        safety_enabled=res.safety,
        reference=sc.reference,
        **safety,
        **extra,
    )


def run_with_progress(sc: Scenario, show: bool = True) -> SimResult:
    """:func:`run_scenario` with a rich progress bar over simulated time."""
    if not show:
        return run_scenario(sc)
    with Progress(transient=True) as bar:
        task = bar.add_task(f"{sc.name} ({sc.method})", total=sc.duration)
        return run_scenario(sc, lambda now: bar.update(task, completed=now))
