"""Every default and physical constant in one place, with its unit.

Robot models (ROBOTIS TurtleBot3 specifications), the paper's robot, the runtime's rates and timeouts, the
nanoseconds in a second, and where the configuration files are. Fleet files, scenario files, the agent, the
bridge and the simulators take their defaults from here; a number that means the same thing anywhere else is
imported, not retyped.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Final, Literal

from pydantic import Field

NS: Final = 1_000_000_000
"""Nanoseconds per second (stamps and monotonic clocks are integer ns)."""

RobotModel = Literal["burger", "waffle_pi"]


@dataclass(frozen=True)
class RobotModelSpec:
    """One TurtleBot3 model's limits: ``v_max`` (m/s) forward speed, ``w_max`` (rad/s) turn rate; and
    ``footprint_m`` (m), the radius about the axle midpoint of the smallest disc holding the body."""

    v_max: float
    w_max: float
    footprint_m: float


def footprint_radius(length_m: float, width_m: float, centre_behind_axle_m: float) -> float:
    """Distance (m) from the axle midpoint to the farthest corner of a ``length x width`` body box whose centre
    lies ``centre_behind_axle_m`` behind the axle: ``hypot(length / 2 + offset, width / 2)``."""
    return math.hypot(0.5 * length_m + centre_behind_axle_m, 0.5 * width_m)


BURGER_FOOTPRINT_M: Final = footprint_radius(0.138, 0.178, 0.032)
"""Burger: body 138 mm long x 178 mm wide (ROBOTIS), collision box centred 0.032 m behind the axle
(turtlebot3_burger URDF), so the rear corners are 0.101 m behind and 0.089 m beside the axle midpoint:
sqrt(0.101^2 + 0.089^2) = 0.135 m."""
WAFFLE_PI_FOOTPRINT_M: Final = footprint_radius(0.281, 0.306, 0.064)
"""Waffle Pi: body 281 mm long x 306 mm wide (ROBOTIS), collision box centred 0.064 m behind the axle
(turtlebot3_waffle_pi URDF): sqrt(0.2045^2 + 0.153^2) = 0.255 m."""

ROBOT_MODELS: Final[dict[str, RobotModelSpec]] = {
    "burger": RobotModelSpec(v_max=0.22, w_max=2.84, footprint_m=BURGER_FOOTPRINT_M),
    "waffle_pi": RobotModelSpec(v_max=0.26, w_max=1.82, footprint_m=WAFFLE_PI_FOOTPRINT_M),
}
"""TurtleBot3 models by the name a fleet file uses (ROBOTIS specifications)."""


@dataclass(frozen=True)
class ControlDefaults:
    """The paper's real-robot settings: control point offset ``L`` (m), ``v_max`` (m/s), ``w_max`` (rad/s)."""

    L: float = 0.05
    v_max: float = 0.2
    w_max: float = 0.9


PAPER_ROBOT: Final = ControlDefaults()
"""The robot of the paper's experiments; also every fleet's default ``control`` limits."""

AGENT_HZ: Final = 20.0
"""Rate (Hz) of the agent's law."""
BRIDGE_HZ: Final = 20.0
"""Rate (Hz) of the bridge's watchdog tick."""
ODOM_HZ: Final = 20.0
"""Rate (Hz) of a TurtleBot3's odometry (turtlebot3_node publishes ``odom`` at 20 Hz)."""
STATUS_HZ: Final = 2.0
"""Rate (Hz) of status messages."""
MAX_RATE_HZ: Final = 1000.0
"""Upper bound (Hz) accepted for any loop rate."""

STALE_AFTER_S: Final = 0.5
"""Default age (s) beyond which any input (neighbour, own pose, command, odometry) is stale: the robot stops."""
LOOP_AFTER_S: Final = 0.1
"""Default oldest (s) the odometry behind an agent's command may be when the command reaches the bridge: a Burger
at 0.22 m/s drives 2.2 cm in it, within the safety filter's default margin (3 cm)."""
LATENCY_ALLOWANCE_S: Final = 0.05
"""Default one-way delay (s) of another robot's message that the safety filter allows for beyond the age it
measures: a constant delay is indistinguishable from clock offset, so no receiver can measure it (a Wi-Fi hop and
a loaded process, docs/safety.md)."""

CONFIGS_ENV: Final = "TRIFORM_CONFIGS"


def configs_dir() -> Path:
    """The ``configs/`` folder: ``$TRIFORM_CONFIGS``, else the repository's, else ``./configs``."""
    env = os.environ.get(CONFIGS_ENV)
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[1] / "configs"
    return here if here.is_dir() else Path.cwd() / "configs"


def known_configs(kind: str) -> list[str]:
    """The names of the files in ``configs/<kind>/`` (without ``.yaml``), sorted."""
    return sorted(q.stem for q in (configs_dir() / kind).glob("*.yaml"))


def find_config(name_or_path: str, kind: str) -> Path | None:
    """A path as given (any file, so that reading it can say what is wrong with it), else
    ``configs/<kind>/<name>.yaml``, else ``None``."""
    p = Path(name_or_path)
    if p.exists() and not p.is_dir():
        return p
    cand = configs_dir() / kind / f"{name_or_path}.yaml"
    return cand if cand.is_file() else None


def repeated(names: Iterable[str]) -> list[str]:
    """The names that occur more than once, sorted (for "names must be unique" checks)."""
    seen: set[str] = set()
    dup: set[str] = set()
    for n in names:
        (dup if n in seen else seen).add(n)
    return sorted(dup)


# Plausible ranges: a value outside one is a typo or an attack, refused with the field's name before any use.
MAX_COORD_M: Final = 1000.0
"""Largest |coordinate| (m) of a start, target or received position: far beyond any lab or field."""


def plausible_position(x: float, y: float, *angles: float) -> bool:
    """Whether ``(x, y)`` (m) lies within :data:`MAX_COORD_M` and every one of ``angles`` (rad) is finite; a NaN
    anywhere is not plausible (it compares false)."""
    return abs(x) <= MAX_COORD_M and abs(y) <= MAX_COORD_M and all(math.isfinite(a) for a in angles)


L_RANGE_M: Final = (1e-3, 1.0)
"""Control point offset ``L`` (m): ahead of the axle, within a robot's length (``L -> 0`` is singular)."""
MAX_SPEED_M_S: Final = 5.0
"""Largest speed limit ``v_max`` (m/s) a file may set (a TurtleBot3 does 0.26)."""
MAX_TURN_RAD_S: Final = 20.0
"""Largest turn-rate limit ``w_max`` (rad/s) a file may set (a Burger does 2.84)."""
MIN_RATE_HZ: Final = 0.1
"""Slowest loop rate (Hz) accepted."""
STALE_RANGE_S: Final = (0.01, 10.0)
"""Staleness timeouts (s): finite, and short enough that a robot on a stale input stops within seconds."""
MAX_AGENTS: Final = 1000
"""Most agents in one formation."""
MAX_DURATION_S: Final = 86_400.0
"""Longest simulated or supervised run (s)."""
MIN_DT_S: Final = 1e-4
"""Shortest simulation output step (s)."""
MAX_SIM_SAMPLES: Final = 20_000_000
"""Most (steps x agents) a single-process simulation records: 24 bytes each, about 0.5 GB."""

Coord = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M, allow_inf_nan=False)]
"""A coordinate (m) in a file: finite and within :data:`MAX_COORD_M`."""
Heading = Annotated[float, Field(ge=-100.0, le=100.0, allow_inf_nan=False)]
"""A heading (rad) in a file: finite and a few turns at most."""
