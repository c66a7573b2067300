"""Batch simulation: many independent fleets at once (trials x agents), under the law of ``agent.law``.

:class:`BatchSim` holds every trial's state in the blocked layout of :mod:`simfleet.batch.kernels.field` and
advances all of them one output step ``dt`` at a time: rounds of compiled gathering and summing, with the law's
:func:`agent.law.pair_sinh` evaluated by numpy over the whole round in between. Holonomic or unicycle robots
(commands saturated at the robot's ``v_max``/``w_max``), the proposed method or the conventional one (a
reconstruction, see ``agent.baseline``: edge tension + virtual relabeling), and an optional network model
(per-link latency, Bernoulli loss with the last value held, sensor noise).

Deterministic from the trials' seeds, trial by trial: trial ``t`` of a batch equals that trial run alone.
Starts inside the law's domain boundary are refused; trials that leave it are flagged and frozen.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from agent import law
from agent.baseline import relabel_batch
from agent.errors import ConfigError, DomainError
from agent.formation import Formation
from agent.kinematics import control_point
from agent.law import edge_lengths
from agent.metrics import shape_tolerance
from agent.types import FloatArray, IntArray
from simfleet.batch.kernels import field as kn
from simfleet.batch.kernels import step as ks
from simfleet.world.scenario import BaselineSpec, Method, RobotSpec, Scenario

DEFAULT_BLOCK = 64
"""Trials per block: the innermost (vectorised) loop length of the kernels."""


@dataclass(frozen=True)
class NetworkSpec:
    """What an agent's measurements of its neighbours go through (every directed link alike).

    ``latency_s`` is rounded to whole output steps; ``loss`` is the probability (0..1) that one message is
    lost (the last received value is held); ``noise_m`` is the standard deviation (m) of Gaussian noise per
    coordinate. ``measured`` forces the sampled-measurement model even when all three are zero, so that a
    sweep's fault-free point runs under the same model as its other points.
    """

    latency_s: float = 0.0
    loss: float = 0.0
    noise_m: float = 0.0
    measured: bool = False

    def __post_init__(self) -> None:
        problems = []
        if not (np.isfinite(self.latency_s) and self.latency_s >= 0.0):
            problems.append(f"latency: {self.latency_s} s must be finite and not negative")
        if not 0.0 <= self.loss < 1.0:
            problems.append(f"loss: {self.loss} must be in [0, 1)")
        if not (np.isfinite(self.noise_m) and self.noise_m >= 0.0):
            problems.append(f"noise: {self.noise_m} m must be finite and not negative")
        if problems:
            raise ConfigError("network", problems)

    @property
    def active(self) -> bool:
        return self.measured or self.latency_s > 0.0 or self.loss > 0.0 or self.noise_m > 0.0


@dataclass(frozen=True)
class BatchSpec:
    """What every trial of one batch shares: formation, method, robot, steps, network, integrator."""

    formation: Formation
    method: Method = "proposed"
    robot: RobotSpec = field(default_factory=RobotSpec)
    dt: float = 0.01
    duration: float = 30.0
    baseline: BaselineSpec = field(default_factory=BaselineSpec)
    network: NetworkSpec = field(default_factory=NetworkSpec)
    tolerance: float | None = None
    order: int = 1
    """Substeps: 1 = explicit Euler, 2 = Heun's explicit trapezoid (two evaluations, closer to
    ``simfleet.sim.engine``)."""

    def __post_init__(self) -> None:
        if self.order not in (1, 2):
            raise ConfigError("batch", [f"order: {self.order} is not 1 (Euler) or 2 (Heun)"])

    @classmethod
    def from_scenario(cls, sc: Scenario, network: NetworkSpec | None = None, order: int = 1) -> BatchSpec:
        return cls(
            formation=sc.formation,
            method=sc.method,
            robot=sc.robot,
            dt=sc.dt,
            duration=sc.duration,
            baseline=sc.baseline,
            network=network or NetworkSpec(),
            tolerance=sc.shape_tolerance,
            order=order,
        )

    @property
    def n_steps(self) -> int:
        return round(self.duration / self.dt)

    @property
    def delay_steps(self) -> int:
        return round(self.network.latency_s / self.dt)

    @property
    def shape_tol(self) -> float:
        """Shape-error tolerance (m): the spec's, else :func:`agent.metrics.shape_tolerance` of the targets."""
        return self.tolerance if self.tolerance is not None else shape_tolerance(self.formation.targets)

    @property
    def unicycle(self) -> bool:
        return self.robot.model == "unicycle"

    def points_of(self, pose: FloatArray) -> FloatArray:
        """Control points (..., N, 2) of poses (..., N, 3) for this robot model."""
        return control_point(pose, self.robot.L) if self.unicycle else np.array(pose[..., :2])


def check_starts(points: FloatArray, formation: Formation, offset: int = 0) -> None:
    """Raise :class:`DomainError` naming the first trial whose start has a connected pair at or inside delta."""
    d = edge_lengths(points, formation.law_graph())
    bad = ~(d > formation.delta)
    if bad.any():
        t, e = (int(x) for x in np.argwhere(bad)[0])
        a, b = formation.edges[e].tolist()
        raise DomainError(
            f"trial {t + offset}: start has agents {a} and {b} {d[t, e]:.4g} m apart, not above delta = "
            f"{formation.delta:g} m (outside the law's domain); {int(bad.any(axis=1).sum())} such trial(s)"
        )


@dataclass(frozen=True)
class _Constants:
    dt: float
    delta: float
    unicycle: bool
    v_max: float
    w_max: float
    delay: int
    loss: float
    noise: float
    order: int


class BatchSim:
    """Trials of start poses ``(T, N, 3)`` (x, y, theta; theta unused by holonomic robots), advanced together."""

    def __init__(
        self,
        spec: BatchSpec,
        start_pose: FloatArray,
        seeds: NDArray[np.uint64] | None = None,
        block: int = DEFAULT_BLOCK,
        trial_offset: int = 0,
    ) -> None:
        f = spec.formation
        pose0 = np.asarray(start_pose, dtype=np.float64)
        if pose0.ndim != 3 or pose0.shape[1:] != (f.n_agents, 3) or len(pose0) == 0:
            raise ConfigError("batch", [f"start poses: shape {pose0.shape}, expected (trials, {f.n_agents}, 3)"])
        if not np.isfinite(pose0).all():
            raise ConfigError("batch", ["start poses: every coordinate must be finite"])
        check_starts(spec.points_of(pose0), f, trial_offset)
        self.spec = spec
        self.n_trials, self.n_agents = n_trials, n = pose0.shape[0], f.n_agents
        self.L = spec.robot.L if spec.unicycle else 0.0
        self.lanes = lanes = max(1, min(block, n_trials))
        self.n_blocks = nb = -(-n_trials // lanes)
        padded = np.concatenate((pose0, np.repeat(pose0[:1], nb * lanes - n_trials, axis=0)))
        self.st = np.zeros((nb, kn.N_FIELDS, n, lanes))
        for c, fld in enumerate(kn.POSE_FIELDS):
            self.st[:, fld] = padded[..., c].reshape(nb, lanes, n).transpose(0, 2, 1)
        self.sc = np.zeros((nb, kn.N_SCALARS, lanes))
        self.sc[:, kn.MIND2] = np.inf
        status = np.full(nb * lanes, float(ks.OK))
        status[n_trials:] = ks.PADDING
        self.sc[:, kn.STATUS] = status.reshape(nb, lanes)
        seed_arr = np.zeros(nb * lanes, dtype=np.uint64)
        if seeds is not None:
            seed_arr[:n_trials] = np.asarray(seeds, dtype=np.uint64)
        self.seeds = seed_arr.reshape(nb, lanes)

        self.conventional = spec.method == "conventional"
        self.e0 = np.ascontiguousarray(f.edges[:, 0])
        self.e1 = np.ascontiguousarray(f.edges[:, 1])
        self.ek, self.ea = f.edge_k.copy(), f.edge_alpha.copy()
        tri = np.zeros((0, 3), dtype=np.int64) if self.conventional else f.triplets
        self.t0, self.t1, self.t2 = (np.ascontiguousarray(tri[:, c]) for c in range(3))
        self.tg = np.zeros(0) if self.conventional else f.tri_gain.copy()
        self.tz = np.zeros(0) if self.conventional else f.tri_area.copy()
        self.measured = spec.network.active
        kv = np.repeat(self.ek, 2) if self.measured else self.ek
        self.view_k = np.ascontiguousarray(np.broadcast_to(kv[None, :, None], (nb, kv.size, lanes)))
        self.dist = np.zeros((nb, kv.size, lanes))
        if self.conventional:
            rr, ss = np.nonzero(~np.eye(n, dtype=bool))
        else:
            rr, ss = np.concatenate((self.e0, self.e1)), np.concatenate((self.e1, self.e0))
        self.links_r, self.links_s = rr.astype(np.int64), ss.astype(np.int64)
        qn = n if self.measured else 1
        self.q = np.zeros((nb, qn, qn, 2, lanes))
        self.hist = np.zeros((nb, spec.delay_steps + 1 if self.measured else 1, qn, 2, lanes))
        self.active = np.zeros(nb, dtype=np.bool_)
        self.all_blocks = np.arange(nb, dtype=np.int64)
        self.blocks = np.zeros(nb, dtype=np.int64)
        self.agent_in = np.tile(np.arange(n, dtype=np.int64), (n_trials, 1))
        """``agent_in[t, slot]``: the agent playing a formation slot (the state is kept in slot order)."""
        self.relabelings = np.zeros(n_trials, dtype=np.int64)
        self.step_index = 0
        self._relabeling = self.conventional and spec.baseline.relabel
        self._relabel_every = max(1, round(spec.baseline.relabel_period / spec.dt))
        self._c = _Constants(
            dt=spec.dt,
            delta=f.delta,
            unicycle=spec.unicycle,
            v_max=spec.robot.v_max if spec.robot.v_max is not None else np.inf,
            w_max=spec.robot.w_max if spec.robot.w_max is not None else np.inf,
            delay=spec.delay_steps,
            loss=spec.network.loss,
            noise=spec.network.noise_m,
            order=spec.order,
        )
        kn.control_points(self.st, spec.unicycle, self.L)
        if self.measured:
            self.q[:] = self.st[:, None, [kn.PX, kn.PY]].transpose(0, 1, 3, 2, 4)
        ks.end_step(self.st, self.sc)

    # ---- the state, per trial, in agent order --------------------------------------------------------------
    def _per_trial(self, fields: list[int]) -> FloatArray:
        """Per-agent fields as (T, N, len(fields)), agent order."""
        a = self.st[:, fields].transpose(0, 3, 2, 1).reshape(-1, self.n_agents, len(fields))[: self.n_trials]
        if not self.conventional:
            return np.ascontiguousarray(a)
        out = np.empty_like(a)
        np.put_along_axis(out, self.agent_in[..., None], a, axis=1)
        return out

    @property
    def points(self) -> FloatArray:
        """Control points (T, N, 2), agent order (m)."""
        return self._per_trial([kn.PX, kn.PY])

    @property
    def pose(self) -> FloatArray:
        """Poses (T, N, 3), agent order; headings wrapped to (-pi, pi]."""
        p = self._per_trial([kn.X, kn.Y, kn.TH])
        p[..., 2] = np.arctan2(np.sin(p[..., 2]), np.cos(p[..., 2]))
        return p

    def _scalar(self, idx: int) -> FloatArray:
        return self.sc[:, idx].reshape(-1)[: self.n_trials]

    @property
    def status(self) -> IntArray:
        """Per trial: ``kernels_step.OK`` or the code of why it was frozen (``kernels_step.STATUS_NAMES``)."""
        return self._scalar(kn.STATUS).astype(np.int64)

    @property
    def left_at_step(self) -> IntArray:
        """The output step during which each trial was frozen; -1 while it runs."""
        return np.where(self.status != ks.OK, self._scalar(kn.LEFT).astype(np.int64), -1)

    @property
    def substeps(self) -> IntArray:
        """Accepted substeps per trial so far."""
        return self._scalar(kn.SUBSTEPS).astype(np.int64)

    @property
    def min_pair_distance(self) -> FloatArray:
        """Smallest distance (m) between any two agents, connected or not, over the output steps so far."""
        return np.asarray(np.sqrt(self._scalar(kn.MIND2)))

    @property
    def speed(self) -> FloatArray:
        """Largest agent speed (m/s) at the last evaluation (for unicycles the bound ``|v| + L |w|``)."""
        return self._scalar(kn.SPEED).copy()

    def field(self) -> FloatArray:
        """Every agent's ``pdot`` (T, N, 2) in m/s at the current state, agent order (as each agent measures)."""
        c = self._c
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            kn.distances(
                self.st, self.sc, self.q, self.all_blocks, self.e0, self.e1, c.delta, self.measured, c.unicycle,
                self.L, self.dist,
            )  # fmt: skip
            sh = law.pair_sinh(self.dist, self.view_k, c.delta)
            kn.field_only(
                self.st, self.sc, self.q, self.all_blocks, self.dist, sh, self.e0, self.e1, self.ek, self.ea,
                c.delta, self.t0, self.t1, self.t2, self.tg, self.tz, not self.conventional, self.measured,
            )  # fmt: skip
        return self._per_trial([kn.UX, kn.UY])

    # ---- stepping ------------------------------------------------------------------------------------------
    def _relabel(self) -> None:
        """Virtual relabeling of every running trial (the conventional method's global broadcast step)."""
        running = self.status == ks.OK
        if not running.any():
            return
        slot_of_new = relabel_batch(self.points, self.spec.formation.targets)
        agent_in_new = np.empty_like(slot_of_new)
        np.put_along_axis(agent_in_new, slot_of_new, np.arange(self.n_agents)[None, :], axis=1)
        agent_in_new[~running] = self.agent_in[~running]
        changed = (agent_in_new != self.agent_in).any(axis=1)
        if not changed.any():
            return
        slot_of_old = np.empty_like(self.agent_in)
        np.put_along_axis(slot_of_old, self.agent_in, np.arange(self.n_agents)[None, :], axis=1)
        full = np.tile(np.arange(self.n_agents), (self.n_blocks * self.lanes, 1))
        full[: self.n_trials] = np.take_along_axis(slot_of_old, agent_in_new, axis=1)
        idx = full.reshape(self.n_blocks, self.lanes, self.n_agents).transpose(0, 2, 1)
        self.st = np.ascontiguousarray(np.take_along_axis(self.st, idx[:, None], axis=2))
        if self.measured:
            self.q = np.take_along_axis(self.q, idx[:, :, None, None, :], axis=1)
            self.q = np.ascontiguousarray(np.take_along_axis(self.q, idx[:, None, :, None, :], axis=2))
            self.hist = np.ascontiguousarray(np.take_along_axis(self.hist, idx[:, None, :, None, :], axis=2))
        self.agent_in = agent_in_new
        self.relabelings += changed
        lane_changed = np.zeros(self.n_blocks * self.lanes, dtype=bool)
        lane_changed[: self.n_trials] = changed
        mode = self.sc[:, kn.MODE].reshape(-1)
        mode[lane_changed] = ks.EVAL_NEEDED
        self.sc[:, kn.MODE] = mode.reshape(self.n_blocks, self.lanes)

    def step(self) -> None:
        """Advance every running trial by one output step ``dt``."""
        if self._relabeling and self.step_index % self._relabel_every == 0:
            self._relabel()
        c = self._c
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            m = ks.open_step(
                self.st, self.sc, self.q, self.hist, self.seeds, self.step_index, c.dt, self.measured, c.unicycle,
                c.order, self.links_r, self.links_s, c.delay, c.loss, c.noise, self.e0, self.e1, c.delta, self.L,
                self.active, self.blocks, self.dist,
            )  # fmt: skip
            while m:
                sh = law.pair_sinh(self.dist[:m], self.view_k[:m], c.delta)
                m = ks.close_round(
                    self.st, self.sc, self.q, self.blocks, m, self.dist, sh, self.e0, self.e1, self.ek, self.ea,
                    c.delta, self.t0, self.t1, self.t2, self.tg, self.tz, not self.conventional, self.measured,
                    c.unicycle, self.L, c.v_max, c.w_max, c.order, self.active,
                )  # fmt: skip
        self.step_index += 1
