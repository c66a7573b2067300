"""Batch simulation: many independent fleets at once (trials x agents), under the law of ``agent.law``.

:class:`BatchSim` holds every trial's state in the blocked layout of :mod:`simfleet.batch.kernels.layout` and
advances all of them one output step ``dt`` at a time, in one compiled call per step (rounds of gathering and
summing the law's own elementwise functions). Holonomic or unicycle robots
(commands saturated at the robot's ``v_max``/``w_max``), the proposed method or the conventional one (a
reconstruction, see ``agent.baseline``: edge tension + virtual relabeling), an optional network model
(per-link latency, Bernoulli loss with the last value held, sensor noise), and the safety filter of
``agent.safety`` (on unless the spec's ``safety.enabled`` is false; each substep then holds every agent's filtered
velocity, as ``simfleet.sim.engine`` does; off, the results are bit for bit those of the law alone). The clearance
metrics (smallest margin to the clearance over all pairs, footprint overlaps) are those of
``simfleet.sim.summary.clearance_metrics``, with the filter on or off.

Deterministic from the trials' seeds, trial by trial: trial ``t`` of a batch equals that trial run alone.
Starts inside the law's domain boundary are refused; trials that leave it are flagged and frozen.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agent.baseline import relabel_batch
from agent.errors import ConfigError
from agent.types import FloatArray, IntArray
from simfleet.batch.kernels import field as kn
from simfleet.batch.kernels import layout
from simfleet.batch.kernels import metrics as km
from simfleet.batch.kernels import safety as ksafe
from simfleet.batch.kernels import step as ks
from simfleet.batch.spec import (
    DEFAULT_BLOCK,
    PREDICT_CAP_S,
    PREDICTIONS,
    BatchSpec,
    NetworkSpec,
    Prediction,
    check_starts,
)

__all__ = [
    "DEFAULT_BLOCK",
    "PREDICTIONS",
    "PREDICT_CAP_S",
    "BatchSim",
    "BatchSpec",
    "NetworkSpec",
    "Prediction",
    "check_starts",
    "kernel_batch",
]


def kernel_batch(spec: BatchSpec, pose: FloatArray, seeds: NDArray[np.uint64] | None, lanes: int) -> layout.Batch:
    """The kernels' data for trials of start poses ``pose`` (T, N, 3), in blocks of ``lanes`` (the last one padded).

    Positions are not checked here (see :func:`check_starts`); :func:`simfleet.batch.kernels.step.prepare` then
    completes the state. Every array is a new writable C-contiguous one, so that batches of any size and
    formation share one compiled type (a read-only or strided view would make numba compile the kernels again).
    """
    f = spec.formation
    n_trials, n = pose.shape[0], f.n_agents
    n_blocks = -(-n_trials // lanes)
    conventional = spec.method == "conventional"
    measured = spec.network.active

    padded = np.concatenate((pose, np.repeat(pose[:1], n_blocks * lanes - n_trials, axis=0)))
    agents = np.zeros((n_blocks, layout.N_FIELDS, n, lanes))
    for c, fld in enumerate(layout.POSE_FIELDS):
        agents[:, fld] = padded[..., c].reshape(n_blocks, lanes, n).transpose(0, 2, 1)
    trials = np.zeros((n_blocks, layout.N_SCALARS, lanes))
    trials[:, layout.MIN_DIST2] = np.inf
    status = np.full(n_blocks * lanes, float(layout.OK))
    status[n_trials:] = layout.PADDING
    trials[:, layout.STATUS] = status.reshape(n_blocks, lanes)
    seed_lanes = np.zeros(n_blocks * lanes, dtype=np.uint64)
    if seeds is not None:
        seed_lanes[:n_trials] = np.asarray(seeds, dtype=np.uint64)
    heard_agents = n if measured else 1
    predicting = measured and spec.network.predict != "none"
    msg_agents = n if predicting else 1
    # with prediction, the slot before the oldest one sent: each message's velocity is its sender's last step
    history_depth = (spec.delay_steps + (2 if predicting else 1)) if measured else 1
    pair_a, pair_b = (np.array(x, dtype=np.int64) for x in np.triu_indices(n, 1))
    enabled = spec.safety.enabled
    state = layout.State(
        agents=agents,
        trials=trials,
        heard=np.zeros((n_blocks, heard_agents, heard_agents, 2, lanes)),
        history=np.zeros((n_blocks, history_depth, heard_agents, 4 if predicting else 2, lanes)),
        heard_msg=np.zeros((n_blocks, msg_agents, msg_agents, 5, lanes)),
        seeds=seed_lanes.reshape(n_blocks, lanes),
        guard=np.zeros((n_blocks, layout.N_GUARD, n if enabled else 1, lanes)),
        body_min2=np.full((n_blocks, pair_a.size, lanes), np.inf),
    )

    def column(a: IntArray, c: int) -> IntArray:
        return np.array(a[:, c], dtype=np.int64)

    triplets = np.zeros((0, 3), dtype=np.int64) if conventional else f.triplets
    law = layout.Law(
        delta=float(f.delta),
        edge_a=column(f.edges, 0),
        edge_b=column(f.edges, 1),
        edge_k=f.edge_k.copy(),
        edge_alpha=f.edge_alpha.copy(),
        tri_i=column(triplets, 0),
        tri_j=column(triplets, 1),
        tri_k=column(triplets, 2),
        tri_gain=np.zeros(0) if conventional else f.tri_gain.copy(),
        tri_area=np.zeros(0) if conventional else f.tri_area.copy(),
        use_area=not conventional,
    )
    robot = layout.Robot(
        unicycle=spec.unicycle,
        L=float(spec.robot.L) if spec.unicycle else 0.0,
        v_max=float(spec.robot.v_max) if spec.robot.v_max is not None else np.inf,
        w_max=float(spec.robot.w_max) if spec.robot.w_max is not None else np.inf,
    )
    if conventional:
        receivers, senders = np.nonzero(~np.eye(n, dtype=bool))
    else:
        receivers = np.concatenate((law.edge_a, law.edge_b))
        senders = np.concatenate((law.edge_b, law.edge_a))
    network = layout.Network(
        measured=measured,
        receivers=receivers.astype(np.int64),
        senders=senders.astype(np.int64),
        delay_steps=spec.delay_steps,
        loss=float(spec.network.loss),
        noise_m=float(spec.network.noise_m),
        predict=PREDICTIONS.index(spec.network.predict) if predicting else 0,
        predict_cap_s=float(spec.network.predict_cap_s),
        dt=float(spec.dt),
    )
    view_k = np.repeat(law.edge_k, 2) if measured else law.edge_k
    sp = spec.safety.params(spec.formation.n_agents, spec.unicycle)
    r = spec.robot
    safety = layout.Safety(
        enabled=enabled,
        clearance=float(spec.clearance),
        gamma=float(sp.gamma),
        share=float(sp.share),
        sensing_range2=float(sp.sensing_range_m**2),
        escape=bool(sp.escape),
        escape_angle=float(np.radians(sp.escape_angle_deg)),
        escape_s=float(sp.escape_s),
        stall_ratio=float(sp.stall_ratio),
        stall_speed=float(sp.stall_speed_mps),
        stall_hold_s=float(sp.stall_hold_s),
        release_ratio=float(sp.release_ratio),
        saturated=spec.unicycle and (r.v_max is not None or r.w_max is not None),
        lateral_max=float(r.L * r.w_max) if spec.unicycle and r.w_max is not None else np.inf,
        disc_v_max=np.inf,
        axle_bodies=r.footprint is not None,
        pair_a=pair_a,
        pair_b=pair_b,
    )
    return layout.Batch(
        state=state,
        law=law,
        robot=robot,
        network=network,
        integrator=layout.Integrator(dt=float(spec.dt), order=spec.order, feed=np.zeros(2)),
        safety=safety,
        round=layout.Round(
            blocks=np.zeros(n_blocks, dtype=np.int64),
            active=np.zeros(n_blocks, dtype=np.bool_),
            dist=np.zeros((n_blocks, view_k.size, lanes)),
            sinh=np.zeros((n_blocks, view_k.size, lanes)),
            view_k=np.tile(view_k[None, :, None], (n_blocks, 1, lanes)),
            rows=np.zeros((3, ksafe.row_capacity(n))),
            lane=np.zeros(lanes),
        ),
    )


class BatchSim:
    """Trials of start poses ``(T, N, 3)`` (x, y, theta; theta unused by holonomic robots), advanced together.

    The kernels' data is :attr:`batch` (:class:`simfleet.batch.kernels.layout.Batch`): the state in blocks of
    lanes, the law's parameters, the robot, the network model, the integrator, and a round's scratch.
    """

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
        self.lanes = max(1, min(block, n_trials))
        self.n_blocks = -(-n_trials // self.lanes)
        self.conventional = spec.method == "conventional"
        self.batch = kernel_batch(spec, pose0, seeds, self.lanes)
        self._handle = layout.handle(self.batch)
        self.agent_in = np.tile(np.arange(n, dtype=np.int64), (n_trials, 1))
        """``agent_in[t, slot]``: the agent playing a formation slot (the state is kept in slot order)."""
        q = f.targets - f.targets.mean(axis=0)
        self._centred_targets = (np.ascontiguousarray(q[:, 0]), np.ascontiguousarray(q[:, 1]))
        """The targets about their centroid, x and y (m): what :meth:`shape_error` fits every sample to."""
        self.relabelings = np.zeros(n_trials, dtype=np.int64)
        self.step_index = 0
        self._relabeling = self.conventional and spec.baseline.relabel
        self._relabel_every = max(1, round(spec.baseline.relabel_period / spec.dt))
        ks.prepare(self._handle)

    @property
    def state(self) -> layout.State:
        """The state arrays (changed in place as the batch advances)."""
        return self.batch.state

    # ---- the state, per trial, in agent order --------------------------------------------------------------
    def _per_trial(self, fields: list[int]) -> FloatArray:
        """Per-agent fields as (T, N, len(fields)), agent order."""
        agents = self.batch.state.agents
        a = agents[:, fields].transpose(0, 3, 2, 1).reshape(-1, self.n_agents, len(fields))[: self.n_trials]
        if not self.conventional:
            return np.ascontiguousarray(a)
        out = np.empty_like(a)
        np.put_along_axis(out, self.agent_in[..., None], a, axis=1)
        return out

    @property
    def points(self) -> FloatArray:
        """Control points (T, N, 2), agent order (m)."""
        return self._per_trial([layout.PX, layout.PY])

    def shape_error(self) -> FloatArray:
        """Each trial's :func:`agent.metrics.shape_error` (m) of its control points now, compiled over the blocked
        state (:func:`simfleet.batch.kernels.metrics.shape_errors`: within a few ulp of numpy's)."""
        out = np.empty(self.n_trials)
        km.shape_errors(self.batch.state.agents, self.n_trials, *self._centred_targets, self.agent_in, out)
        return out

    @property
    def pose(self) -> FloatArray:
        """Poses (T, N, 3), agent order; headings wrapped to (-pi, pi]."""
        p = self._per_trial([layout.X, layout.Y, layout.TH])
        p[..., 2] = np.arctan2(np.sin(p[..., 2]), np.cos(p[..., 2]))
        return p

    def _scalar(self, idx: int) -> FloatArray:
        return self.batch.state.trials[:, idx].reshape(-1)[: self.n_trials]

    @property
    def status(self) -> IntArray:
        """Per trial: ``OK`` or the code of why it was frozen (``simfleet.batch.kernels.layout.STATUS_NAMES``)."""
        return self._scalar(layout.STATUS).astype(np.int64)

    @property
    def left_at_step(self) -> IntArray:
        """The output step during which each trial was frozen; -1 while it runs."""
        return np.where(self.status != layout.OK, self._scalar(layout.LEFT_AT).astype(np.int64), -1)

    @property
    def substeps(self) -> IntArray:
        """Accepted substeps per trial so far."""
        return self._scalar(layout.SUBSTEPS).astype(np.int64)

    @property
    def min_pair_distance(self) -> FloatArray:
        """Smallest distance (m) between any two agents, connected or not, over the output steps so far."""
        return np.asarray(np.sqrt(self._scalar(layout.MIN_DIST2)))

    @property
    def min_clearance_margin(self) -> FloatArray:
        """Smallest distance minus clearance (m) over all pairs, connected or not, and the output steps so far."""
        return np.asarray(np.sqrt(self._scalar(layout.MIN_DIST2)) - self.spec.clearance)

    @property
    def footprint_overlaps(self) -> IntArray:
        """Pairs whose bodies overlapped at an output step so far (:attr:`BatchSpec.overlap_m`)."""
        d = np.sqrt(self.batch.state.body_min2).transpose(0, 2, 1).reshape(-1, self.batch.safety.pair_a.size)
        return np.asarray((d[: self.n_trials] < self.spec.overlap_m).sum(axis=1), dtype=np.int64)

    @property
    def safety_active_steps(self) -> IntArray:
        """Agent-steps (agents x output steps) in which the filter changed a nominal velocity."""
        return self._scalar(layout.SAFETY_ACTIVE).astype(np.int64)

    @property
    def safety_infeasible_steps(self) -> IntArray:
        """Agent-steps in which the filter's constraints could not all be met (a pair already inside its clearance)."""
        return self._scalar(layout.SAFETY_INFEASIBLE).astype(np.int64)

    @property
    def deadlock_escapes(self) -> IntArray:
        """Deadlock escapes started."""
        return self._scalar(layout.ESCAPES).astype(np.int64)

    @property
    def speed(self) -> FloatArray:
        """Largest agent speed (m/s) at the last evaluation (for unicycles the bound ``|v| + L |w|``)."""
        return self._scalar(layout.SPEED).copy()

    def field(self) -> FloatArray:
        """Every agent's ``pdot`` (T, N, 2) in m/s at the current state, agent order (as each agent measures)."""
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            kn.close_field(self._handle, kn.open_field(self._handle))
        return self._per_trial([layout.UX, layout.UY])

    # ---- stepping ------------------------------------------------------------------------------------------
    def _relabel(self) -> None:
        """Virtual relabeling of every running trial (the conventional method's global broadcast step)."""
        running = self.status == layout.OK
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
        # in place: the kernels hold these very arrays
        state = self.batch.state
        state.agents[...] = np.take_along_axis(state.agents, idx[:, None], axis=2)
        if self.batch.safety.enabled:
            state.guard[...] = np.take_along_axis(state.guard, idx[:, None], axis=2)
        pairs = self.batch.safety
        pair_of = np.zeros((self.n_agents, self.n_agents), dtype=np.int64)
        pair_of[pairs.pair_a, pairs.pair_b] = pair_of[pairs.pair_b, pairs.pair_a] = np.arange(pairs.pair_a.size)
        src = pair_of[idx[:, pairs.pair_a], idx[:, pairs.pair_b]]
        state.body_min2[...] = np.take_along_axis(state.body_min2, src, axis=1)
        if self.batch.network.measured:
            heard = np.take_along_axis(state.heard, idx[:, :, None, None, :], axis=1)
            state.heard[...] = np.take_along_axis(heard, idx[:, None, :, None, :], axis=2)
            state.history[...] = np.take_along_axis(state.history, idx[:, None, :, None, :], axis=2)
            if self.batch.network.predict:
                msg = np.take_along_axis(state.heard_msg, idx[:, :, None, None, :], axis=1)
                state.heard_msg[...] = np.take_along_axis(msg, idx[:, None, :, None, :], axis=2)
        self.agent_in = agent_in_new
        self.relabelings += changed
        lane_changed = np.zeros(self.n_blocks * self.lanes, dtype=bool)
        lane_changed[: self.n_trials] = changed
        mode = state.trials[:, layout.MODE].reshape(-1)
        mode[lane_changed] = ks.EVAL_NEEDED
        state.trials[:, layout.MODE] = mode.reshape(self.n_blocks, self.lanes)

    def step(self) -> None:
        """Advance every running trial by one output step ``dt``."""
        if self._relabeling and self.step_index % self._relabel_every == 0:
            self._relabel()
        handle, batch = self._handle, self.batch
        ref = self.spec.reference
        if ref is not None:
            batch.integrator.feed[:] = ref.step_velocity(self.step_index * self.spec.dt, self.spec.dt)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            ks.advance(handle, self.step_index)
        self.step_index += 1
