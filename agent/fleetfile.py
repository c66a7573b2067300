"""The fleet file (``configs/fleets/*.yaml``): robots, formation, rates, timeouts, Zenoh endpoints, network faults.

Robot ``i`` in ``robots`` plays agent ``i`` of the formation (and of each of ``shapes``: other formations of the
same robots the fleet may be taken to live, ``triform fleet shape``; each validated as the formation is). A
robot's ``start`` is the pose (x m, y m, heading rad) of its axle midpoint in the *fleet frame* when its odometry
reads zero: a TurtleBot3's odometry restarts at (0, 0, 0) on every boot, so this is how the bridge places it in
the fleet frame.

The speed limits a bridge applies are the tighter of the robot model's (Burger 0.22 m/s, 2.84 rad/s;
Waffle Pi 0.26 m/s, 1.82 rad/s) and the fleet's ``control`` limits (the paper's 0.2 m/s, 0.9 rad/s).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from agent.codec import NAME_RE, CmdVelType
from agent.defaults import (
    AGENT_HZ,
    BRIDGE_HZ,
    L_RANGE_M,
    LOOP_AFTER_S,
    MAX_COORD_M,
    MAX_DURATION_S,
    MAX_RATE_HZ,
    MAX_SPEED_M_S,
    MAX_TURN_RAD_S,
    MIN_RATE_HZ,
    ODOM_HZ,
    PAPER_ROBOT,
    ROBOT_MODELS,
    STALE_AFTER_S,
    STALE_RANGE_S,
    STATUS_HZ,
    Coord,
    Heading,
    RobotModel,
    configs_dir,
    find_config,
    known_configs,
    repeated,
)
from agent.errors import ConfigError, FormationError
from agent.files import pydantic_problems, read_yaml
from agent.formation import Formation, build_formation, load_formation
from agent.kinematics import control_point
from agent.law import edge_lengths
from agent.peers import point_speed_m_s
from agent.region import MAX_CELLS_PER_RADIUS, RegionSpec, hearing_range_m
from agent.safetyspec import SafetySpec, body_clearance
from agent.sources import DriftSpec, PoseSpec, RmwZenohSpec
from agent.types import FloatArray
from agent.zconfig import ZenohSettings


def _robot_name(v: str) -> str:
    if not NAME_RE.match(v):
        raise ValueError(f"{v!r} is not a robot name (a letter, then letters, digits or _; like tb3_0)")
    return v


class RobotEntry(BaseModel):
    """One robot: its name (its ROS namespace), model, start pose in the fleet frame, cmd_vel type, ROS path."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str
    model: RobotModel = "burger"
    start: tuple[Coord, Coord, Heading] = Field(description="x (m), y (m), heading (rad) in the fleet frame")
    cmd_vel: Literal["Twist", "TwistStamped", "auto"] = Field(
        default="TwistStamped",
        description="the type the robot's cmd_vel subscription has (Twist on Humble and turtlebot3 <= 2.2.5, "
        "TwistStamped on Jazzy and later); a bridge refuses to drive a robot that subscribes another. "
        "auto: the type the robot's subscription is discovered to have (backends dds and rclpy only)",
    )
    backend: Literal["ros2dds", "rmw_zenoh", "dds", "rclpy"] = "ros2dds"
    ros_domain_id: int = Field(default=0, ge=0, le=232)
    options: dict[str, Any] = Field(default_factory=dict, description="backend-specific settings")
    pose: PoseSpec | None = Field(default=None, description="where the robot's position comes from (default: fleet's)")
    rmw_zenoh: RmwZenohSpec = RmwZenohSpec()
    drift: DriftSpec | None = Field(default=None, description="simulated robots: odometry error (default: fleet's)")

    @field_validator("name")
    @classmethod
    def _check_name(cls, v: str) -> str:
        return _robot_name(v)

    @model_validator(mode="after")
    def _auto_needs_discovery(self) -> RobotEntry:
        if self.cmd_vel == "auto" and self.backend not in ("dds", "rclpy"):
            raise ValueError(
                f"cmd_vel: auto needs backend dds or rclpy (the {self.backend} backend cannot discover it yet)"
            )
        return self

    @property
    def cmd_vel_guess(self) -> CmdVelType:
        """``cmd_vel``, or TwistStamped (Jazzy's) for ``auto``: what simulators and stand-ins give the robot."""
        return "TwistStamped" if self.cmd_vel == "auto" else self.cmd_vel


class ControlSpec(BaseModel):
    """The control point offset ``L`` (m) and the fleet's speed limits (m/s, rad/s; none = the model's)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    L: float = Field(default=PAPER_ROBOT.L, ge=L_RANGE_M[0], le=L_RANGE_M[1])
    v_max: float | None = Field(default=PAPER_ROBOT.v_max, gt=0.0, le=MAX_SPEED_M_S)
    w_max: float | None = Field(default=PAPER_ROBOT.w_max, gt=0.0, le=MAX_TURN_RAD_S)


class RatesSpec(BaseModel):
    """Rates (Hz): the agent's law, the bridge's watchdog tick, simulated odometry, status messages.

    ``agent_mode``: ``arrival`` (an agent computes its command as soon as its own control point arrives) or
    ``timer`` (every ``1 / agent_hz`` s from whatever has arrived: the earlier design, kept for comparison).
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    agent_mode: Literal["arrival", "timer"] = "arrival"
    agent_hz: float = Field(default=AGENT_HZ, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    bridge_hz: float = Field(default=BRIDGE_HZ, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    odom_hz: float = Field(default=ODOM_HZ, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)
    status_hz: float = Field(default=STATUS_HZ, ge=MIN_RATE_HZ, le=100.0)


class TimeoutsSpec(BaseModel):
    """Ages (s) beyond which an input is stale and the robot is stopped.

    ``neighbour_s``: a neighbour's relative position (agent outputs zero); ``pose_s``: the agent's own
    control point; ``command_s``: the agent's command at the bridge; ``odom_s``: odometry at the bridge.
    ``loop_s``: the odometry a command was computed from, when the command reaches the bridge (the bridge's clock).
    ``clock_offset_s`` bounds the robots' clocks, so that a lasting delay is age and not offset.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    neighbour_s: float = Field(default=STALE_AFTER_S, ge=STALE_RANGE_S[0], le=STALE_RANGE_S[1])
    pose_s: float = Field(default=STALE_AFTER_S, ge=STALE_RANGE_S[0], le=STALE_RANGE_S[1])
    command_s: float = Field(default=STALE_AFTER_S, ge=STALE_RANGE_S[0], le=STALE_RANGE_S[1])
    odom_s: float = Field(default=STALE_AFTER_S, ge=STALE_RANGE_S[0], le=STALE_RANGE_S[1])
    loop_s: float | None = Field(
        default=LOOP_AFTER_S,
        ge=STALE_RANGE_S[0],
        le=STALE_RANGE_S[1],
        description="oldest (s) the odometry a command answers may be when the command reaches the bridge, on the "
        "bridge's own clock: an older command was computed for where the robot was and stops it (with "
        "rates.agent_mode timer, one agent period more); null: not checked",
    )
    clock_offset_s: float | None = Field(
        default=None,
        ge=0.0,
        le=STALE_RANGE_S[1],
        description="largest offset (s) between two robots' clocks, as `triform doctor` measures it: a message "
        "longer on its way than this is that much older (a lasting backlog goes stale); null: no bound, any "
        "offset may be a clock's (`fleet up` runs every process on one clock and takes 0, unless it rehearses "
        "clocks set apart)",
    )


class LinkFault(BaseModel):
    """Faults on one directed link: loss and duplication probabilities, delay (s) and its spread, reordering."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    loss: float = Field(default=0.0, ge=0.0, le=1.0)
    latency_s: float = Field(default=0.0, ge=0.0, le=10.0)
    jitter_s: float = Field(default=0.0, ge=0.0, le=10.0)
    duplicate: float = Field(default=0.0, ge=0.0, le=1.0)
    reorder: float = Field(default=0.0, ge=0.0, le=1.0)


class LinkOverride(LinkFault):
    """Faults of the link ``from`` -> ``to`` (robot names), replacing the default for it."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)
    from_: str = Field(alias="from")
    to: str


CELLS_ABOVE = 12
"""``network.proximity: auto`` listens by region (:mod:`agent.region`) in fleets of more robots than this: below it
every robot is near every other in most arenas, and the cells would only add a second put per message."""


class NetworkSpec(BaseModel):
    """The agents' network. ``emulated``: relayed by the simulated fleet's emulator (with these faults);
    otherwise agents listen to each other directly (real robots). ``seed`` makes the faults reproducible.

    ``proximity``: how an agent listening directly hears the robots near it with the safety filter on: ``all``, on
    every robot's ``rel/out``; ``cells``, by region (:mod:`agent.region`), on the grid cells near it, ``cell_m`` (m)
    square (default half the sensing range); ``auto``, by region in fleets of more than :data:`CELLS_ABOVE` robots.
    The emulator relays by range itself, so an emulated network ignores both."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    emulated: bool = True
    proximity: Literal["auto", "all", "cells"] = "auto"
    cell_m: float | None = Field(default=None, gt=0.0, le=MAX_COORD_M, description="m; default sensing range / 2")
    seed: int = 0
    default: LinkFault = LinkFault()
    links: list[LinkOverride] = Field(default_factory=list)


class RunSpec(BaseModel):
    """When ``triform fleet up`` stops: the formation held for ``hold_s`` seconds, or ``timeout_s`` passed."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    timeout_s: float = Field(default=60.0, gt=0.0, le=MAX_DURATION_S)
    hold_s: float = Field(default=2.0, ge=0.0, le=MAX_DURATION_S)
    shape_tolerance: float | None = Field(default=None, gt=0.0, description="m; default 5% of the target RMS radius")


class OpsSpec(BaseModel):
    """The operator's channel (``triform fleet stop|resume``).

    ``stop_channel``: every bridge holds its robot at zero while it cannot hear the stop channel's liveliness token
    (:func:`agent.keys.stop_channel`, held by ``triform router --fleet``), since a robot that cannot hear a stop
    must not move. ``triform fleet up`` and ``triform deploy render`` write it on; off, a bridge drives whoever
    holds the token (fleets run against a bare router).
    """

    model_config = ConfigDict(extra="forbid")
    stop_channel: bool = False


class FleetSpec(BaseModel):
    """The fleet file as written."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str = Field(description="the fleet's name: the first chunk of every fleet key")
    frame: str = Field(default="fleet", description="the fleet frame's id in every message header")
    scenario: str | None = Field(default=None, description="the `triform sim` scenario this fleet mirrors")
    formation: str | dict[str, Any]
    shapes: list[str | dict[str, Any]] = Field(
        default_factory=list,
        max_length=64,
        description="other formations of the same robots the fleet may take live (`triform fleet shape`); "
        "empty: any formation of the same robots",
    )
    robots: list[RobotEntry]
    control: ControlSpec = ControlSpec()
    rates: RatesSpec = RatesSpec()
    timeouts: TimeoutsSpec = TimeoutsSpec()
    ops: OpsSpec = OpsSpec()
    zenoh: ZenohSettings = ZenohSettings()
    network: NetworkSpec = NetworkSpec()
    run: RunSpec = RunSpec()
    safety: SafetySpec = Field(
        default_factory=SafetySpec, description="the safety filter every agent applies (enabled: false, the law alone)"
    )
    pose: PoseSpec = Field(default_factory=PoseSpec, description="every robot's pose source unless its own says")
    drift: DriftSpec = Field(default_factory=DriftSpec, description="simulated robots' odometry error")
    description: str = ""

    @field_validator("name", "frame")
    @classmethod
    def _check_names(cls, v: str) -> str:
        return _robot_name(v)

    @model_validator(mode="after")
    def _unique(self) -> FleetSpec:
        names = [r.name for r in self.robots]
        dup = repeated(names)
        if dup:
            raise ValueError(f"robots: names must be unique, repeated: {', '.join(dup)}")
        known = set(names)
        for n, link in enumerate(self.network.links):
            for end in (link.from_, link.to):
                if end not in known:
                    raise ValueError(f"network.links[{n}]: {end!r} is not one of the robots")
        return self


@dataclass(frozen=True)
class Fleet:
    """A validated fleet file with its formation resolved."""

    spec: FleetSpec
    formation: Formation
    source: str
    shapes: tuple[Formation, ...] = ()
    """The formations of ``spec.shapes``, resolved (the fleet's ``formation`` is always one it may take)."""

    @property
    def name(self) -> str:
        return self.spec.name

    def as_data(self) -> dict[str, Any]:
        """The fleet file as a mapping, its formation and shapes inline (so it reads the same from any folder)."""
        data = self.spec.model_dump(mode="json", by_alias=True)
        data["formation"] = self.formation.to_spec()
        data["shapes"] = [f.to_spec() for f in self.shapes]
        return data

    def reshaped(self, formation: Mapping[str, Any], source: str) -> Fleet:
        """The same fleet (robots, starts, limits, safety) in ``formation`` (a formation file's mapping), validated
        exactly as a fleet file's formation is and, when the fleet lists ``shapes``, one of them or its own
        formation; :class:`ConfigError` naming each problem otherwise."""
        data = self.as_data()
        data["formation"] = dict(formation)
        fleet = build_fleet(data, source)
        allowed = (self.formation, *self.shapes)
        if self.shapes and not any(same_law(fleet.formation, f) for f in allowed):
            names = ", ".join(f.name for f in allowed)
            raise ConfigError(
                source, [f"formation: {fleet.formation.name!r} is not one of the fleet's shapes ({names})"]
            )
        return fleet

    def operator_shape(self, formation_json: str) -> Fleet:
        """The fleet in an operator's formation (a :class:`~agent.codec.FormationShape`'s JSON), validated as
        :meth:`reshaped`; a :class:`~agent.errors.TriformError` if it is no JSON of a formation this fleet may
        take."""
        return self.reshaped(formation_mapping(formation_json), "operator shape")

    @property
    def robot_names(self) -> list[str]:
        return [r.name for r in self.spec.robots]

    def robot(self, name: str) -> RobotEntry:
        for r in self.spec.robots:
            if r.name == name:
                return r
        raise ConfigError(self.source, [f"robots: no robot named {name!r} (robots: {', '.join(self.robot_names)})"])

    def index(self, name: str) -> int:
        return self.robot_names.index(self.robot(name).name)

    def neighbours(self, name: str) -> list[str]:
        """Names of the robots connected to ``name`` in the formation graph."""
        names = self.robot_names
        return [names[j] for j in self.formation.neighbours(self.index(name))]

    def neighbours_in_any_shape(self, name: str) -> list[str]:
        """Names of the robots connected to ``name`` in the formation or in any of ``shapes`` (robot order)."""
        i = self.index(name)
        linked = {j for f in (self.formation, *self.shapes) for j in f.neighbours(i)}
        return [n for j, n in enumerate(self.robot_names) if j in linked]

    def pose(self, name: str) -> PoseSpec:
        """Where ``name``'s position comes from: its own ``pose``, else the fleet's."""
        return self.robot(name).pose or self.spec.pose

    def drift(self, name: str) -> DriftSpec:
        """``name``'s simulated odometry error: its own ``drift``, else the fleet's."""
        return self.robot(name).drift or self.spec.drift

    def limits(self, name: str) -> tuple[float, float]:
        """(|v| m/s, |w| rad/s) for ``name``: the tighter of its model's and the fleet's."""
        model = ROBOT_MODELS[self.robot(name).model]
        v_model, w_model = model.v_max, model.w_max
        c = self.spec.control
        return (min(v_model, c.v_max or v_model), min(w_model, c.w_max or w_model))

    def clearance(self, a: str, b: str) -> float:
        """Clearance (m) robots ``a`` and ``b`` keep between their control points (:func:`body_clearance`):
        their models' footprints, each with the control point offset ``L``, and ``safety.margin_m``."""
        L = self.spec.control.L
        fa, fb = (ROBOT_MODELS[self.robot(n).model].footprint_m for n in (a, b))
        return body_clearance(fa, L, fb, L, self.spec.safety.margin_m, self.formation.delta)

    def hearing_range_m(self) -> float:
        """How near (m) another robot's last message must place it for an agent to hear it
        (:func:`agent.region.hearing_range_m` of the fleet's fastest control point)."""
        s = self.spec
        fastest = max(point_speed_m_s(r.model, s.control.L) for r in s.robots)
        return hearing_range_m(s.safety.sensing_range_m, fastest, s.timeouts.neighbour_s)

    def region(self) -> RegionSpec | None:
        """The cells an agent listens on by region (:mod:`agent.region`, hysteresis half a cell), or ``None``
        where it does not: the emulated network, the filter off, ``network.proximity`` all (or auto in a small
        fleet)."""
        s, net = self.spec, self.spec.network
        if net.emulated or not s.safety.enabled or net.proximity == "all":
            return None
        if net.proximity == "auto" and len(s.robots) <= CELLS_ABOVE:
            return None
        cell = net.cell_m or s.safety.sensing_range_m / 2.0
        return RegionSpec(cell_m=cell, radius_m=self.hearing_range_m(), hysteresis_m=cell / 2.0)

    def with_safety(self, enabled: bool) -> Fleet:
        """The same fleet with the safety filter on or off."""
        spec = self.spec.model_copy(update={"safety": self.spec.safety.model_copy(update={"enabled": enabled})})
        fleet = Fleet(spec=spec, formation=self.formation, source=self.source, shapes=self.shapes)
        problems = safety_problems(fleet) if enabled else []
        if problems:
            raise ConfigError(self.source, problems)
        return fleet

    @property
    def start_pose(self) -> FloatArray:
        """Start poses (N, 3) in the fleet frame, robot order."""
        return np.array([r.start for r in self.spec.robots], dtype=np.float64)

    @property
    def start_points(self) -> FloatArray:
        """Start control points (N, 2) in the fleet frame."""
        return control_point(self.start_pose, self.spec.control.L)


def find_fleet_file(name_or_path: str) -> Path | None:
    """A path as given, else ``configs/fleets/<name>.yaml``, else ``None``."""
    return find_config(name_or_path, "fleets")


def same_law(a: Formation, b: Formation) -> bool:
    """``a`` and ``b`` give every agent the same law: the same graph, gains, ``delta`` and areas (names aside)."""
    if a.n_agents != b.n_agents or a.edges.shape != b.edges.shape or a.triplets.shape != b.triplets.shape:
        return False
    if not (np.array_equal(a.edges, b.edges) and np.array_equal(a.triplets, b.triplets)):
        return False
    pairs = ((a.edge_k, b.edge_k), (a.edge_alpha, b.edge_alpha), (a.tri_area, b.tri_area), (a.tri_gain, b.tri_gain))
    return bool(np.isclose(a.delta, b.delta) and all(np.allclose(x, y, rtol=1e-9, atol=0.0) for x, y in pairs))


def resolve_formation(value: str | Mapping[str, Any], source: str, base: Path | None = None) -> Formation:
    """A fleet file's formation: a path (relative to ``base``), a name in ``configs/formations``, or a mapping;
    :class:`FormationError` otherwise."""
    if isinstance(value, str):
        fpath = Path(value)
        if not fpath.is_absolute() and base is not None and (base / fpath).is_file():
            fpath = base / fpath
        if not fpath.is_file():
            fpath = configs_dir() / "formations" / f"{value}.yaml"
        return load_formation(fpath)
    return build_formation(value, source)


def formation_mapping(formation_json: str) -> dict[str, Any]:
    """The mapping an operator's formation JSON holds; :class:`ConfigError` if it is no JSON object (nesting too
    deep for the parser included: a hostile payload may be a hundred thousand brackets)."""
    try:
        data = json.loads(formation_json)
    except (ValueError, RecursionError) as exc:
        raise ConfigError("operator shape", [f"not JSON ({type(exc).__name__})"]) from None
    if not isinstance(data, dict):
        raise ConfigError("operator shape", ["not a formation"])
    return data


def build_fleet(data: Any, source: str, base: Path | None = None) -> Fleet:
    """Validate a fleet mapping; a ``formation`` (or ``shapes``) path is relative to ``base`` (the file's folder).
    Each of ``shapes`` is validated as the formation is, for the same robots."""
    if not isinstance(data, Mapping):
        raise ConfigError(source, ["a fleet file is a mapping"])
    try:
        spec = FleetSpec.model_validate(data)
    except ValidationError as err:
        raise ConfigError(source, pydantic_problems(err)) from None
    try:
        formation = resolve_formation(spec.formation, f"{source} (formation)", base)
    except FormationError as err:
        raise ConfigError(source, [f"formation: {p}" for p in str(err).splitlines()]) from None
    shapes: list[Formation] = []
    problems = []
    for n, value in enumerate(spec.shapes):
        try:
            shapes.append(resolve_formation(value, f"{source} (shapes[{n}])", base))
        except FormationError as err:
            problems += [f"shapes[{n}]: {p}" for p in str(err).splitlines()]
    if problems:
        raise ConfigError(source, problems)
    for n, other in enumerate(shapes):
        data_n = {**spec.model_dump(mode="json", by_alias=True), "formation": other.to_spec(), "shapes": []}
        try:
            build_fleet(data_n, source)
        except ConfigError as err:
            problems += [f"shapes[{n}] ({other.name}): {p}" for p in err.problems]
    if problems:
        raise ConfigError(source, problems)
    if len(spec.robots) != formation.n_agents:
        problems.append(f"robots: {len(spec.robots)} robots for a formation of {formation.n_agents} agents")
    if not np.isfinite(np.array([r.start for r in spec.robots], dtype=float)).all():
        problems.append("robots: every start coordinate and heading must be finite")
    if problems:
        raise ConfigError(source, problems)
    fleet = Fleet(spec=spec, formation=formation, source=source, shapes=tuple(shapes))
    d = edge_lengths(fleet.start_points, formation.law_graph())
    bad = np.flatnonzero(~(d > formation.delta))
    if bad.size:
        a, b = (fleet.robot_names[int(x)] for x in formation.edges[bad[0]])
        raise ConfigError(
            source,
            [f"robots: {a} and {b} start {d[bad[0]]:.4g} m apart, not above delta = {formation.delta:g} m"],
        )
    if spec.safety.enabled:
        problems = safety_problems(fleet)
        if problems:
            raise ConfigError(source, problems)
    return fleet


def safety_problems(fleet: Fleet) -> list[str]:
    """What makes the fleet's ``safety`` unusable (one line each): the filter's settings at the agents' period
    against the largest clearance, and the first pair of robots that starts inside its clearance (the filter
    could not be met from the first step)."""
    names = fleet.robot_names
    models = [r.model for r in fleet.spec.robots]
    first = {m: names[models.index(m)] for m in dict.fromkeys(models)}  # a clearance depends on the models only
    kinds = list(first)
    by_kind = np.array([[fleet.clearance(first[a], first[b]) for b in kinds] for a in kinds])
    kind = np.array([kinds.index(m) for m in models], dtype=np.intp)
    iu, ju = np.triu_indices(len(names), 1)  # every pair in the order (0, 1), (0, 2), ..., (1, 2), ...
    clearance = by_kind[kind[iu], kind[ju]]
    s = fleet.spec
    largest = float(clearance.max(initial=0.0))
    problems = [
        f"safety.{p}"
        for p in s.safety.params(fleet.formation.n_agents, unicycle=True).problems(1.0 / s.rates.agent_hz, largest)
    ]
    t = fleet.formation.targets
    edges = {(int(x), int(y)) for x, y in np.sort(fleet.formation.edges, axis=1).tolist()}
    target_d = np.hypot(*(t[iu] - t[ju]).T)
    if iu.size:
        k = int(np.argmin(target_d - clearance))
        i, j = int(iu[k]), int(ju[k])
        a, b, d = names[i], names[j], float(target_d[k])
        if d < clearance[k]:
            what = f"edge {i}-{j}" if (i, j) in edges else f"unconnected agents {i} and {j}"
            problems.append(
                f"formation: {what} wants {d:.4g} m between robots {a} and {b}, below their clearance "
                f"{clearance[k]:.4g} m ({models[i]} and {models[j]} footprints and "
                f"L = {s.control.L:g} m each, safety.margin_m {s.safety.margin_m:g} m)"
            )
    cell = s.network.cell_m
    if cell is not None and cell * MAX_CELLS_PER_RADIUS < (hearing := fleet.hearing_range_m()):
        problems.append(
            f"network.cell_m: {cell:g} m cells would have an agent listen on over {MAX_CELLS_PER_RADIUS} cells across "
            f"its hearing range ({hearing:.3g} m); at least {hearing / MAX_CELLS_PER_RADIUS:.3g} m"
        )
    p = fleet.start_points
    inside = np.flatnonzero(np.hypot(*(p[iu] - p[ju]).T) < clearance)
    if inside.size:
        k = int(inside[0])
        i, j = int(iu[k]), int(ju[k])
        problems.append(
            f"robots: {names[i]} and {names[j]} start {float(np.hypot(*(p[i] - p[j]))):.4g} m apart, inside their "
            f"clearance {clearance[k]:.4g} m "
            f"(footprints and L = {s.control.L:g} m each, safety.margin_m {s.safety.margin_m:g} m)"
        )
    return problems


def load_fleet(name_or_path: str) -> Fleet:
    """A fleet from a path, or by name from ``configs/fleets``; :class:`ConfigError` naming the file and field."""
    path = find_fleet_file(name_or_path)
    if path is None:
        known = known_configs("fleets")
        raise ConfigError(name_or_path, [f"no such file, nor a fleet in configs/fleets (known: {', '.join(known)})"])
    data = read_yaml(path, ConfigError)
    return build_fleet(data, str(path), path.parent)


class ShapeLatch:
    """The operator's newest valid shape of a fleet: it takes ``FLEET/_ops/shape`` payloads, keeps the highest
    version whose formation is valid for the fleet (:meth:`Fleet.operator_shape`; the fleet file's own is version 0)
    and counts the others as ``refused``. ``triform router --fleet`` answers queries on that key with it, for agents
    that start later; the live view draws its formation. Thread-safe."""

    def __init__(self, fleet: Fleet) -> None:
        import threading

        self.fleet = fleet
        self._lock = threading.Lock()
        self.version = 0
        self.raw: bytes | None = None
        self.formation: Formation = fleet.formation
        self.refused = 0

    def on_shape(self, raw: bytes) -> bool:
        """Keep ``raw`` if it is a newer valid shape; ``True`` if kept."""
        from agent import codec
        from agent.codec import FormationShape
        from agent.errors import TriformError

        try:
            m = codec.decode(raw, FormationShape)
            with self._lock:
                if m.version <= self.version:
                    return False
            formation = self.fleet.operator_shape(m.formation).formation
        except TriformError:  # undecodable, not JSON, or no valid shape of the fleet
            with self._lock:
                self.refused += 1
            return False
        with self._lock:
            if m.version <= self.version:  # a newer one came meanwhile
                return False
            self.version, self.raw, self.formation = m.version, raw, formation
        return True

    def current(self) -> tuple[int, Formation]:
        """The version kept and its formation."""
        with self._lock:
            return self.version, self.formation

    def replies(self, key: str) -> list[tuple[str, bytes]]:
        with self._lock:
            return [] if self.raw is None else [(key, self.raw)]
