"""Scenario files: a formation, a fleet's start, a robot model, and how long to run.

Format: ``shared/contracts/scenario.example.yaml``. Start positions are the robots' own positions
(the axle midpoint for a unicycle); the law acts on control points ``L`` ahead of them.

Bodies and the safety filter (``agent.safety``): a robot that names a TurtleBot3 model (``robot.turtlebot3``) or
gives a footprint radius (``robot.footprint_m``, m about the axle midpoint, which overrides the model's) has a
body; two such robots keep the clearance ``2 (footprint + L) + safety.margin_m`` between control points (``L = 0``
when holonomic). The paper's point robots (no footprint) keep ``delta``. A formation whose target shape puts two
robots closer than their clearance is refused. ``safety`` holds the filter's settings (on unless
``enabled: false``, which runs the published law alone).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from agent.defaults import (
    L_RANGE_M,
    MAX_AGENTS,
    MAX_DURATION_S,
    MAX_SIM_SAMPLES,
    MAX_SPEED_M_S,
    MAX_TURN_RAD_S,
    MIN_DT_S,
    PAPER_ROBOT,
    ROBOT_MODELS,
    Coord,
    Heading,
    RobotModel,
    find_config,
    known_configs,
)
from agent.errors import ConfigError, DomainError, FormationError
from agent.files import pydantic_problems, read_yaml
from agent.formation import Formation, build_formation, load_formation
from agent.kinematics import control_point
from agent.law import edge_lengths
from agent.reference import Reference
from agent.safetyspec import SafetySpec as SafetySpec
from agent.safetyspec import body_clearance
from agent.types import FloatArray

SAMPLE_BYTES = 24
"""Bytes one agent-step takes in a recorded trajectory (control point x, y and heading, float64)."""

Method = Literal["proposed", "conventional"]
Outcome = Literal["formed", "out_of_order", "reflected", "folded", "not_formed", "left_domain"]
"""How a run ends: in order; right shape with agents in other slots; the mirror image; every edge length met
in a wrong shape; none of these (stuck); or outside the law's domain."""


class RobotSpec(BaseModel):
    """``holonomic`` (the control point is driven directly) or ``unicycle`` (eq. 1-4)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    model: Literal["holonomic", "unicycle"] = "holonomic"
    L: float = Field(default=PAPER_ROBOT.L, ge=L_RANGE_M[0], le=L_RANGE_M[1], description="control point offset (m)")
    v_max: float | None = Field(
        default=None, gt=0.0, le=MAX_SPEED_M_S, description="|v| limit (m/s); none = no saturation"
    )
    w_max: float | None = Field(
        default=None, gt=0.0, le=MAX_TURN_RAD_S, description="|w| limit (rad/s); none = no saturation"
    )
    turtlebot3: RobotModel | None = Field(default=None, description="a TurtleBot3 model, for its footprint")
    footprint_m: float | None = Field(
        default=None, gt=0.0, le=10.0, description="footprint radius (m) about the axle midpoint; overrides the model's"
    )

    @property
    def footprint(self) -> float | None:
        """Footprint radius (m) about the axle midpoint; ``None`` for the paper's point robots."""
        if self.footprint_m is not None:
            return self.footprint_m
        return None if self.turtlebot3 is None else ROBOT_MODELS[self.turtlebot3].footprint_m

    @property
    def offset(self) -> float:
        """Control point offset (m) ahead of the robot's position: ``L`` for a unicycle, 0 for a holonomic robot."""
        return self.L if self.model == "unicycle" else 0.0

    def describe_body(self) -> str:
        name = self.turtlebot3 if self.footprint_m is None else "given"
        return f"{name} footprint {self.footprint:.3g} m + L {self.offset:g} m each"


class LineStart(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)
    from_: tuple[Coord, Coord] = Field(alias="from")
    to: tuple[Coord, Coord]


class RandomStart(BaseModel):
    """Uniform in the box ``[low, high]``, every pair farther apart than ``min_separation`` (m)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    seed: int = 0
    low: tuple[Coord, Coord] = (-1.0, -1.0)
    high: tuple[Coord, Coord] = (1.0, 1.0)
    min_separation: float | None = Field(default=None, gt=0.0, description="default 1.5 delta")


class StartSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    positions: list[tuple[Coord, Coord]] | None = Field(default=None, max_length=MAX_AGENTS)
    headings: list[Heading] | None = Field(default=None, max_length=MAX_AGENTS)
    line: LineStart | None = None
    random: RandomStart | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> StartSpec:
        given = [k for k in ("positions", "line", "random") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of positions, line, random (got {', '.join(given) or 'none'})")
        return self


class BaselineSpec(BaseModel):
    """Settings of the conventional method (a reconstruction, see ``agent.baseline``)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    relabel: bool = True
    relabel_period: float = Field(default=0.5, gt=0.0, description="seconds between virtual relabelings")


MAX_WAYPOINTS = 10_000


class MoveSpec(BaseModel):
    """The formation led by a virtual leader (``agent.reference``): along ``path`` (waypoints, m; only their
    differences matter) at ``speed_mps`` (m/s), or at a constant ``velocity`` (m/s) until the run ends; from
    ``start_s`` (s) on."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    path: list[tuple[Coord, Coord]] | None = Field(default=None, min_length=2, max_length=MAX_WAYPOINTS)
    speed_mps: float | None = Field(default=None, gt=0.0, le=MAX_SPEED_M_S, description="m/s along the path")
    velocity: tuple[float, float] | None = Field(default=None, description="m/s, instead of a path")
    start_s: float = Field(default=0.0, ge=0.0, le=MAX_DURATION_S, description="s before the leader sets off")

    @model_validator(mode="after")
    def _one_way(self) -> MoveSpec:
        if (self.path is None) == (self.velocity is None):
            raise ValueError("give either path (with speed_mps) or velocity")
        if self.path is not None and self.speed_mps is None:
            raise ValueError("a path needs speed_mps")
        if self.velocity is not None and self.speed_mps is not None:
            raise ValueError("speed_mps goes with a path; a velocity carries its own speed")
        if self.velocity is not None and not 0.0 < math.hypot(*self.velocity) <= MAX_SPEED_M_S:
            raise ValueError(f"velocity: its speed must be above 0 and at most {MAX_SPEED_M_S:g} m/s")
        if self.path is not None and not np.any(np.diff(np.array(self.path), axis=0)):
            raise ValueError("path: its waypoints are all the same point")
        return self

    def reference(self, duration_s: float) -> Reference:
        """The leader of a run ``duration_s`` seconds long."""
        if self.velocity is not None:
            return Reference.constant(np.array(self.velocity), max(duration_s - self.start_s, 0.0) + 1.0, self.start_s)
        assert self.speed_mps is not None and self.path is not None
        return Reference(np.array(self.path, dtype=np.float64), self.speed_mps, self.start_s)

    @property
    def speed(self) -> float:
        """The leader's speed (m/s)."""
        return self.speed_mps if self.speed_mps is not None else math.hypot(*(self.velocity or (0.0, 0.0)))


class ReshapeSpec(BaseModel):
    """The fleet taken to another ``formation`` of the same robots, live, as ``triform fleet shape`` does: in
    ``triform fleet up``, ``at_s`` seconds after every process is up and once the first formation has held
    (``triform sim`` runs the first formation only)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    at_s: float = Field(ge=0.0, le=MAX_DURATION_S, description="s after the start")
    formation: str | dict[str, Any]


class ScenarioSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str
    formation: str | dict[str, Any]
    method: Method = "proposed"
    robot: RobotSpec = RobotSpec()
    start: StartSpec
    duration: float = Field(default=30.0, gt=0.0, le=MAX_DURATION_S, description="simulated seconds")
    dt: float = Field(default=0.01, ge=MIN_DT_S, le=1.0, description="output and control step (s)")
    baseline: BaselineSpec = BaselineSpec()
    safety: SafetySpec = SafetySpec()
    move: MoveSpec | None = None
    reshape: ReshapeSpec | None = None
    shape_tolerance: float | None = Field(default=None, gt=0.0, description="m; default 5% of the target RMS radius")
    description: str = ""
    expect: dict[Method, Outcome | list[Outcome]] = Field(
        default_factory=dict, description="what the paper reports per method"
    )


@dataclass(frozen=True)
class Scenario:
    """A validated scenario with its formation and start resolved."""

    name: str
    formation: Formation
    method: Method
    robot: RobotSpec
    start_pose: FloatArray
    duration: float
    dt: float
    baseline: BaselineSpec
    shape_tolerance: float | None
    source: str
    description: str = ""
    expect: dict[Method, Outcome | list[Outcome]] = field(default_factory=dict)
    safety: SafetySpec = field(default_factory=SafetySpec)
    move: MoveSpec | None = None
    reshape_at_s: float | None = None
    """When (s) the fleet is taken to :attr:`reshape_to` (``triform sim``: every agent in that step; ``fleet up``:
    by the operator's shape), if it is."""
    reshape_to: Formation | None = None

    @property
    def reference(self) -> Reference | None:
        """The virtual leader the formation follows, if it moves."""
        return None if self.move is None else self.move.reference(self.duration)

    @property
    def start_points(self) -> FloatArray:
        """Start control points (N, 2): the law's state."""
        return control_point(self.start_pose, self.robot.offset)

    @property
    def clearance(self) -> float:
        """Clearance (m) between any two control points (every robot of a scenario is alike)."""
        return robot_clearance(self.robot, self.formation.delta, self.safety.margin_m)

    def with_method(self, method: Method) -> Scenario:
        return Scenario(**{**self.__dict__, "method": method})

    def with_safety(self, enabled: bool) -> Scenario:
        """The same scenario with the safety filter on or off."""
        return Scenario(**{**self.__dict__, "safety": self.safety.model_copy(update={"enabled": enabled})})


def robot_clearance(robot: RobotSpec, delta: float, margin: float) -> float:
    """Clearance (m) between two such robots' control points: ``delta`` for point robots, else
    ``2 (footprint + offset) + margin`` (:func:`agent.safetyspec.body_clearance`)."""
    r = robot.footprint
    return body_clearance(r, robot.offset, r, robot.offset, margin, delta)


def clearance_problems(formation: Formation, robot: RobotSpec, safety: SafetySpec, dt: float) -> list[str]:
    """The safety settings' problems, then the tightest pair of the target shape closer than the clearance.

    One line each; the formation's line names the edge (or the unconnected pair) and the robots.
    """
    clearance = robot_clearance(robot, formation.delta, safety.margin_m)
    problems = [
        f"safety.{p}" for p in safety.params(formation.n_agents, robot.model == "unicycle").problems(dt, clearance)
    ]
    return problems + shape_fit_problems(formation, robot, safety)


def shape_fit_problems(formation: Formation, robot: RobotSpec, safety: SafetySpec) -> list[str]:
    """The tightest pair of the target shape closer than the robots' clearance, if any: one line naming the edge
    (or the unconnected pair) and the robots. Filter or not, robots whose bodies overlap at the targets cannot
    hold the shape."""
    clearance = robot_clearance(robot, formation.delta, safety.margin_m)
    problems: list[str] = []
    t = formation.targets
    d = np.hypot(t[:, None, 0] - t[None, :, 0], t[:, None, 1] - t[None, :, 1])
    np.fill_diagonal(d, np.inf)
    a, b = (int(x) for x in np.unravel_index(int(np.argmin(d)), d.shape))
    if d[a, b] < clearance:
        a, b = min(a, b), max(a, b)
        edges = {(int(x), int(y)) for x, y in np.sort(formation.edges, axis=1).tolist()}
        what = f"edge {a}-{b}" if (a, b) in edges else f"unconnected agents {a} and {b}"
        body = "point robots" if robot.footprint is None else robot.describe_body()
        problems.append(
            f"formation: {what} wants {d[a, b]:.4g} m between robots {a} and {b}, below their clearance "
            f"{clearance:.4g} m ({body}, margin {safety.margin_m:g} m)"
        )
    return problems


def resolve_config(name_or_path: str, kind: str) -> Path:
    """A path as given, else ``configs/<kind>/<name>.yaml``; raises :class:`ConfigError` when neither exists."""
    found = find_config(name_or_path, kind)
    if found is not None:
        return found
    known = known_configs(kind)
    raise ConfigError(name_or_path, [f"no such file, nor a {kind[:-1]} in configs/{kind} (known: {', '.join(known)})"])


def random_positions(n: int, spec: RandomStart, delta: float) -> FloatArray:
    """``n`` points uniform in the box, every pair farther apart than ``min_separation`` (rejection)."""
    sep = spec.min_separation if spec.min_separation is not None else 1.5 * delta
    rng = np.random.default_rng(spec.seed)
    low, high = np.asarray(spec.low), np.asarray(spec.high)
    pts: list[FloatArray] = []
    for _ in range(200_000):
        q = rng.uniform(low, high)
        if all(float(np.hypot(*(q - o))) > sep for o in pts):
            pts.append(q)
            if len(pts) == n:
                return np.array(pts)
    raise ValueError(f"cannot place {n} agents {sep:g} m apart in the box {list(low)}..{list(high)}")


def _start_pose(start: StartSpec, n: int, delta: float, model: str) -> tuple[FloatArray, list[str]]:
    problems: list[str] = []
    headings: FloatArray | None = None
    if start.positions is not None:
        pos = np.asarray(start.positions, dtype=float)
        if pos.shape != (n, 2):
            return np.zeros((0, 3)), [f"start.positions: {len(start.positions)} given for {n} agents"]
    elif start.line is not None:
        a, b = np.asarray(start.line.from_), np.asarray(start.line.to)
        pos = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
        headings = np.full(n, float(np.arctan2(*(b - a)[::-1])))
    else:
        assert start.random is not None
        try:
            pos = random_positions(n, start.random, delta)
        except ValueError as exc:
            return np.zeros((0, 3)), [f"start.random: {exc}"]
        headings = np.random.default_rng(start.random.seed + 1).uniform(-np.pi, np.pi, n)
    if start.headings is not None:
        if len(start.headings) != n:
            problems.append(f"start.headings: {len(start.headings)} given for {n} agents")
        else:
            headings = np.asarray(start.headings, dtype=float)
    if headings is None:
        headings = np.zeros(n)
    if not (np.isfinite(pos).all() and np.isfinite(headings).all()):
        problems.append("start: every coordinate and heading must be finite")
    return np.column_stack((pos, headings)), problems


def _formation(value: str | dict[str, Any], field_name: str, source: str, base: Path | None) -> Formation:
    """A scenario's formation: a path (relative to ``base``), a name in ``configs/formations``, or a mapping."""
    if isinstance(value, str):
        fpath = Path(value)
        if not fpath.is_absolute() and base is not None:
            fpath = base / fpath
        if not fpath.is_file():
            try:
                fpath = resolve_config(value, "formations")
            except ConfigError as err:
                raise ConfigError(source, [f"{field_name}: {value!r}: {p}" for p in err.problems]) from None
        return load_formation(fpath)
    try:
        return build_formation(value, f"{source} ({field_name})")
    except FormationError as err:
        raise ConfigError(source, [f"{field_name}: {p}" for p in err.problems]) from None


def build_scenario(data: Any, source: str, base: Path | None = None) -> Scenario:
    """Validate a scenario mapping; a ``formation`` path is relative to ``base`` (the file's folder)."""
    try:
        spec = ScenarioSpec.model_validate(data)
    except ValidationError as err:
        raise ConfigError(source, pydantic_problems(err)) from None
    formation = _formation(spec.formation, "formation", source, base)
    reshape_to = None if spec.reshape is None else _formation(spec.reshape.formation, "reshape.formation", source, base)
    pose, problems = _start_pose(spec.start, formation.n_agents, formation.delta, spec.robot.model)
    problems += clearance_problems(formation, spec.robot, spec.safety, spec.dt)
    if reshape_to is not None:
        if reshape_to.n_agents != formation.n_agents:
            problems.append(
                f"reshape.formation: {reshape_to.n_agents} agents, not the {formation.n_agents} robots of the run"
            )
        problems += [f"reshape.{p}" for p in clearance_problems(reshape_to, spec.robot, spec.safety, spec.dt)]
    if spec.move is not None and spec.robot.v_max is not None and spec.move.speed >= spec.robot.v_max:
        problems.append(
            f"move: the leader's {spec.move.speed:g} m/s is not below robot.v_max {spec.robot.v_max:g} m/s "
            "(the robots could not keep up and shape at once)"
        )
    samples = (spec.duration / spec.dt + 1.0) * formation.n_agents
    if samples > MAX_SIM_SAMPLES:
        gib = samples * SAMPLE_BYTES / 2**30
        problems.append(
            f"duration/dt: {spec.duration:g} s at {spec.dt:g} s for {formation.n_agents} agents records "
            f"{samples:.3g} samples (~{gib:.3g} GiB), more than {MAX_SIM_SAMPLES:.3g}"
        )
    if problems:
        raise ConfigError(source, problems)
    sc = Scenario(
        name=spec.name,
        formation=formation,
        method=spec.method,
        robot=spec.robot,
        start_pose=pose,
        duration=spec.duration,
        dt=spec.dt,
        baseline=spec.baseline,
        shape_tolerance=spec.shape_tolerance,
        source=source,
        description=spec.description,
        expect=spec.expect,
        safety=spec.safety,
        move=spec.move,
        reshape_at_s=None if spec.reshape is None else spec.reshape.at_s,
        reshape_to=reshape_to,
    )
    check_in_domain(sc.start_points, formation, f"{source}: start")
    return sc


def check_in_domain(points: FloatArray, formation: Formation, where: str) -> None:
    """Raise :class:`DomainError` naming the pair if two connected agents are not farther apart than delta."""
    d = edge_lengths(points, formation.law_graph())
    bad = np.flatnonzero(~(d > formation.delta))
    if bad.size:
        a, b = formation.edges[bad[0]].tolist()
        raise DomainError(
            f"{where}: agents {a} and {b} are {d[bad[0]]:.4g} m apart, not above delta = {formation.delta:g} m "
            "(outside the law's domain)"
        )


def load_scenario(name_or_path: str) -> Scenario:
    """A scenario from a path, or by name from ``configs/scenarios``."""
    path = resolve_config(name_or_path, "scenarios")
    data = read_yaml(path, ConfigError)
    return build_scenario(data, str(path), path.parent)
