"""What a batch is, without the kernels that run it: :class:`BatchSpec` (the formation, robot, network model and
safety filter of every trial of a batch), :class:`NetworkSpec`, and the check of the trials' starts.

Nothing here imports numba: a process that only hands batches to worker processes (``triform experiment``'s own,
:func:`simfleet.batch.run.run_batch`) describes them and reads their results without loading the compiled kernels;
:mod:`simfleet.batch.engine` runs them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from agent.defaults import STALE_AFTER_S
from agent.errors import ConfigError, DomainError
from agent.formation import Formation
from agent.kinematics import control_point
from agent.law import edge_lengths
from agent.metrics import tolerance_of
from agent.reference import Reference
from agent.safetyspec import SafetySpec
from agent.types import FloatArray
from simfleet.world.scenario import (
    BaselineSpec,
    Method,
    RobotSpec,
    Scenario,
    clearance_problems,
    robot_clearance,
    shape_fit_problems,
)

DEFAULT_BLOCK = 64
"""Trials per block: the innermost (vectorised) loop length of the kernels."""
START_GAP_M = 0.02
"""Robots with bodies start with their control points at least this far (m) outside their clearance."""


Prediction = Literal["none", "receipt", "stamp"]
PREDICTIONS: tuple[Prediction, ...] = ("none", "receipt", "stamp")
"""How a receiver predicts a held position to the present (:class:`NetworkSpec`'s ``predict``)."""
PREDICT_CAP_S = STALE_AFTER_S
"""Longest age (s) a held position is predicted by unless said: the runtime's neighbour timeout."""


@dataclass(frozen=True)
class NetworkSpec:
    """What an agent's measurements of its neighbours go through (every directed link alike).

    ``latency_s`` is rounded to whole output steps; ``loss`` is the probability (0..1) that one message is
    lost (the last received value is held); ``noise_m`` is the standard deviation (m) of Gaussian noise per
    coordinate. ``measured`` forces the sampled-measurement model even when all three are zero, so that a
    sweep's fault-free point runs under the same model as its other points.

    ``predict`` is the receivers' latency compensation (:func:`agent.predict.predicted_point`): each message
    also carries the velocity its sender drove over the output step before it, and a receiver moves the held
    position on by that velocity times the message's age, at most ``predict_cap_s`` (the runtime's neighbour
    timeout). ``"stamp"``: the age since the message was sent (clocks the receiver can trust, to within what
    ``triform doctor`` measures); ``"receipt"``: the age since it arrived, which is what an agent measures when
    it trusts no clock (a constant latency then looks like clock offset and is not compensated; a position
    held through lost messages is); ``"none"``: the held position as it came.
    """

    latency_s: float = 0.0
    loss: float = 0.0
    noise_m: float = 0.0
    measured: bool = False
    predict: Prediction = "none"
    predict_cap_s: float = PREDICT_CAP_S

    def __post_init__(self) -> None:
        problems = []
        if not (np.isfinite(self.latency_s) and self.latency_s >= 0.0):
            problems.append(f"latency: {self.latency_s} s must be finite and not negative")
        if not 0.0 <= self.loss < 1.0:
            problems.append(f"loss: {self.loss} must be in [0, 1)")
        if not (np.isfinite(self.noise_m) and self.noise_m >= 0.0):
            problems.append(f"noise: {self.noise_m} m must be finite and not negative")
        if self.predict not in PREDICTIONS:
            problems.append(f"predict: {self.predict!r} is not one of {', '.join(PREDICTIONS)}")
        if not (np.isfinite(self.predict_cap_s) and self.predict_cap_s >= 0.0):
            problems.append(f"predict_cap_s: {self.predict_cap_s} s must be finite and not negative")
        if problems:
            raise ConfigError("network", problems)

    @property
    def active(self) -> bool:
        return self.measured or self.latency_s > 0.0 or self.loss > 0.0 or self.noise_m > 0.0


@dataclass(frozen=True)
class BatchSpec:
    """What every trial of one batch shares: formation, method, robot, steps, network, integrator, safety filter."""

    formation: Formation
    method: Method = "proposed"
    robot: RobotSpec = field(default_factory=RobotSpec)
    dt: float = 0.01
    duration: float = 30.0
    baseline: BaselineSpec = field(default_factory=BaselineSpec)
    network: NetworkSpec = field(default_factory=NetworkSpec)
    tolerance: float | None = None
    order: int = 1
    """Substeps of the law alone: 1 = explicit Euler, 2 = Heun's explicit trapezoid (two evaluations, closer to
    ``simfleet.sim.engine``'s RK4). With the safety filter on, every substep holds the filtered velocities (1 only)."""
    safety: SafetySpec = field(default_factory=SafetySpec)
    """The safety filter's settings (a scenario's ``safety``); on by default."""
    reference: Reference | None = None
    """The virtual leader a moving formation follows (a scenario's ``move``): its velocity over each output step is
    added to every agent's field, as :mod:`simfleet.sim.engine` does; ``None``: the formation holds still."""

    def __post_init__(self) -> None:
        if self.order not in (1, 2):
            raise ConfigError("batch", [f"order: {self.order} is not 1 (Euler) or 2 (Heun)"])
        if not self.safety.enabled:  # the law alone: no filter settings to judge, yet bodies must fit the shape
            problems = shape_fit_problems(self.formation, self.robot, self.safety)
        else:
            problems = clearance_problems(self.formation, self.robot, self.safety, self.dt)
            if self.order != 1:
                problems.append(
                    f"order: {self.order} needs the safety filter off (with it on, each substep holds the filtered "
                    "velocities, as agents do: order 1)"
                )
        if problems:
            raise ConfigError("batch", problems)

    @classmethod
    def from_scenario(
        cls, sc: Scenario, network: NetworkSpec | None = None, order: int = 1, safety: bool | None = None
    ) -> BatchSpec:
        """The scenario's settings; ``safety`` turns its filter on or off (default: as the scenario says)."""
        if sc.reshape_to is not None:
            raise ConfigError(
                sc.source, ["reshape: the batch simulator runs one formation; run a reshape with triform sim, fleet up"]
            )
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
            safety=sc.safety if safety is None else sc.safety.model_copy(update={"enabled": safety}),
            reference=sc.reference,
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
        return tolerance_of(self.formation.targets, self.tolerance)

    @property
    def unicycle(self) -> bool:
        return self.robot.model == "unicycle"

    @property
    def clearance(self) -> float:
        """Clearance (m) between any two control points (``simfleet.world.scenario.robot_clearance``)."""
        return robot_clearance(self.robot, self.formation.delta, self.safety.margin_m)

    @property
    def start_separation(self) -> float | None:
        """Separation (m) of the robots' start positions for robots with bodies: their control points (each ``L``
        ahead, headings random) outside the clearance by :data:`START_GAP_M`; ``None`` for point robots (the
        starts' own ``1.5 delta``, so their trials are those of before)."""
        if self.robot.footprint is None:
            return None
        return max(1.5 * self.formation.delta, self.clearance + 2.0 * self.robot.offset + START_GAP_M)

    @property
    def overlap_m(self) -> float:
        """Distance (m) below which two bodies overlap: ``2 footprint`` between axle midpoints, else ``delta``
        between control points (point robots), as in ``simfleet.sim.engine.summarize_run``."""
        r = self.robot.footprint
        return self.formation.delta if r is None else 2.0 * r

    def with_safety(self, enabled: bool) -> BatchSpec:
        """The same spec with the safety filter on or off."""
        return replace(self, safety=self.safety.model_copy(update={"enabled": enabled}))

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
