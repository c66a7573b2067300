"""``triform fleet move``: the operator's virtual leader, which a running formation follows.

The leader walks a path (``agent.reference.Reference``) from the fleet's centroid and, every period, tells every
agent the velocity to hold until the next message (``FLEET/_ops/leader``); each agent adds it to its law's command
while it is fresh. The law is blind to where the formation is, so what a robot loses to saturation (a unicycle
turning) is never made up by the agents; the leader watches the robots' ``rel/out`` and adds a correction towards
where it has led the centroid. When the path ends and the fleet has arrived, on Ctrl-C or on an error, the leader
says zero; if it dies instead, its velocity goes stale at every agent within the neighbour timeout and the
formation stops moving (it keeps its shape).

:class:`LeaderSchedule` is the logic without I/O (times passed in); :func:`run_move` puts it on the network.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from agent import codec, keys
from agent.codec import LeaderVelocity, RelativePosition
from agent.defaults import MAX_COORD_M, MAX_SPEED_M_S, Coord
from agent.errors import CodecError, ConfigError, TriformError
from agent.files import pydantic_problems, read_yaml
from agent.fleetfile import Fleet
from agent.reference import Reference
from agent.transport import Received, Transport

MAX_WAYPOINTS = 10_000
ZERO_REPEATS = 3
"""Zero velocities sent at the end (reliable delivery; a few in case one subscriber reconnects meanwhile)."""


class PathFile(BaseModel):
    """A path file: ``path`` (waypoints, m, in the fleet frame; only their differences matter)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    path: list[tuple[Coord, Coord]] = Field(min_length=2, max_length=MAX_WAYPOINTS)


def load_path(path: Path) -> np.ndarray:
    """The waypoints (K, 2) of a path file; :class:`ConfigError` naming the field otherwise."""
    data = read_yaml(path, ConfigError)
    try:
        spec = PathFile.model_validate(data)
    except ValidationError as err:
        raise ConfigError(str(path), pydantic_problems(err)) from None
    w = np.array(spec.path, dtype=np.float64)
    if not np.any(np.diff(w, axis=0)):
        raise ConfigError(str(path), ["path: its waypoints are all the same point"])
    return w


def leader_for(fleet: Fleet, waypoints: np.ndarray, speed_mps: float, source: str) -> Reference:
    """The leader of ``fleet`` along ``waypoints`` at ``speed_mps``: refused unless slower than every robot."""
    slowest = min(fleet.limits(n)[0] for n in fleet.robot_names)
    problems = []
    if not (math.isfinite(speed_mps) and 0.0 < speed_mps <= MAX_SPEED_M_S):
        problems.append(f"speed: {speed_mps:g} m/s is not above 0 and at most {MAX_SPEED_M_S:g} m/s")
    elif speed_mps >= slowest:
        problems.append(
            f"speed: {speed_mps:g} m/s is not below the slowest robot's {slowest:g} m/s "
            "(the robots could not keep up and shape at once)"
        )
    if problems:
        raise ConfigError(source, problems)
    return Reference(waypoints, speed_mps)


SETTLE_S = 15.0
"""Longest time (s) the leader waits at the end of its path for the formation to arrive."""
ARRIVED_M = 0.01
"""The fleet's centroid this close (m) to the leader's end point has arrived."""
FRESH_S = 1.0
"""A robot's position older than this (s) does not count towards the centroid."""


@dataclass
class LeaderSchedule:
    """What the leader says, and when: the mean velocity over each coming period (feed-forward), plus, once the
    fleet's centroid is known, ``gain_per_s`` times how far the centroid is from where the leader has led it, so
    what a robot's saturation or a late message loses is made up; at most ``v_cap_mps``; zero at the end.

    ``origin`` is the centroid (m) when the leader set off (``None``: feed-forward only)."""

    ref: Reference
    frame: str
    period_s: float
    v_cap_mps: float
    gain_per_s: float = 1.0
    origin: np.ndarray | None = None
    seq: int = 0

    def goal(self, elapsed_s: float) -> np.ndarray | None:
        """Where the centroid should be (m) at ``elapsed_s``."""
        return None if self.origin is None else self.origin + self.ref.displacement(elapsed_s)

    def velocity(self, elapsed_s: float, centroid: np.ndarray | None) -> np.ndarray:
        ff = self.ref.step_velocity(elapsed_s, self.period_s) if elapsed_s < self.ref.end_s else np.zeros(2)
        goal = self.goal(elapsed_s + self.period_s)
        v = ff if goal is None or centroid is None else ff + self.gain_per_s * (goal - centroid)
        speed = float(np.hypot(v[0], v[1]))
        out: np.ndarray = v * (self.v_cap_mps / speed) if speed > self.v_cap_mps else v
        return out

    def message(self, v: np.ndarray, wall_ns: int) -> LeaderVelocity:
        self.seq = codec.wrap_seq(self.seq + 1)
        return LeaderVelocity(self.frame, wall_ns, self.seq, float(v[0]), float(v[1]))

    def miss_m(self, centroid: np.ndarray | None) -> float | None:
        """Distance (m) of ``centroid`` from the path's end (``None`` when either is unknown)."""
        goal = self.goal(self.ref.end_s)
        return None if goal is None or centroid is None else float(np.hypot(*(goal - centroid)))

    def done(self, elapsed_s: float, centroid: np.ndarray | None) -> bool:
        """The path is walked and the fleet has arrived, or it has had :data:`SETTLE_S` to."""
        if elapsed_s < self.ref.end_s:
            return False
        miss = self.miss_m(centroid)
        return miss is None or miss <= ARRIVED_M or elapsed_s >= self.ref.end_s + SETTLE_S


class Positions:
    """Every robot's latest control point (m) from its ``rel/out``, for the fleet's centroid."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self._lock = threading.Lock()
        self._last: dict[str, tuple[float, float, float]] = {}
        self.dropped = 0

    def on_relative(self, rx: Received) -> None:
        sender = keys.sender_of_relative(rx.key)
        try:
            m = codec.decode(rx.payload, RelativePosition)
            if sender not in self.fleet.robot_names or m.sender != sender or m.reference != self.fleet.spec.frame:
                raise CodecError("not one of the fleet's robots")
            if max(abs(m.x), abs(m.y)) > MAX_COORD_M:
                raise CodecError("implausible position")
        except CodecError:
            with self._lock:
                self.dropped += 1
            return
        with self._lock:
            self._last[sender] = (m.x, m.y, time.monotonic())

    def centroid(self) -> np.ndarray | None:
        """The mean control point (m) when every robot was heard within :data:`FRESH_S`, else ``None``."""
        now = time.monotonic()
        with self._lock:
            pts = [v for v in self._last.values() if now - v[2] <= FRESH_S]
        if len(pts) < len(self.fleet.robot_names):
            return None
        out: np.ndarray = np.array([p[:2] for p in pts]).mean(axis=0)
        return out


class MoveError(TriformError):
    """The leader could not be put on the network."""


def run_move(
    fleet: Fleet,
    ref: Reference,
    transport: Transport,
    rate_hz: float,
    progress: Callable[[float, float], None] | None = None,
    wait_s: float = 10.0,
) -> dict[str, Any]:
    """Lead ``fleet`` along ``ref`` through an open ``transport`` at ``rate_hz``; ``progress(walked_m, length_m)``
    after each message. Returns what happened: messages sent, the centroid (m) at the start, the goal and at the
    end, and how far (m) it ended from the goal (``miss_m``).

    Waits up to ``wait_s`` for the agents to listen and every robot's position (an error otherwise); ends with
    zero.
    """
    pub = transport.publisher(keys.leader(fleet.name))
    where = Positions(fleet)
    transport.subscribe(keys.all_rel_out(fleet.name), where.on_relative)
    deadline = time.monotonic() + wait_s
    while not pub.matching() or where.centroid() is None:
        if time.monotonic() > deadline:
            what = "no agent listens" if not pub.matching() else "not every robot's position arrives"
            raise MoveError(f"fleet {fleet.name!r}: {what} after {wait_s:g} s; is the fleet running?")
        time.sleep(0.05)
    slowest = min(fleet.limits(n)[0] for n in fleet.robot_names)
    sched = LeaderSchedule(ref, fleet.spec.frame, 1.0 / rate_hz, min(1.5 * ref.speed_mps, 0.9 * slowest))
    sched.origin = where.centroid()
    t0 = time.monotonic()
    k = 0
    try:
        while True:
            elapsed = time.monotonic() - t0
            c = where.centroid()
            if sched.done(elapsed, c):
                break
            pub.put(codec.encode(sched.message(sched.velocity(elapsed, c), time.time_ns())))
            if progress is not None:
                progress(min(elapsed, ref.duration_s) * ref.speed_mps, ref.length_m)
            k += 1
            time.sleep(max(0.0, t0 + k * sched.period_s - time.monotonic()))
    finally:
        for _ in range(ZERO_REPEATS):
            pub.put(codec.encode(sched.message(np.zeros(2), time.time_ns())))
    end = where.centroid()
    goal = sched.goal(ref.end_s)

    def listed(a: np.ndarray | None) -> list[float] | None:
        return None if a is None else [float(x) for x in a]

    return {
        "messages": k + ZERO_REPEATS,
        "origin": listed(sched.origin),
        "goal": listed(goal),
        "end": listed(end),
        "miss_m": sched.miss_m(end),
        "dropped": where.dropped,
    }


def move_main(
    fleet_name: str,
    connect: list[str] | None,
    by: tuple[float, float] | None,
    path: Path | None,
    speed_mps: float,
    rate_hz: float,
    show_progress: bool,
) -> dict[str, Any]:
    """``triform fleet move``: the fleet, its leader, the network; returns :func:`run_move`'s result."""
    from rich.progress import BarColumn, Progress, TextColumn

    from agent.fleetfile import load_fleet
    from bridge.ops_cli import open_fleet_transport

    fleet = load_fleet(fleet_name)
    if (by is None) == (path is None):
        raise ConfigError("triform fleet move", ["give either --by DX DY or --path FILE"])
    if by is not None:
        if not all(math.isfinite(x) and abs(x) <= 1e4 for x in by) or by == (0.0, 0.0):
            raise ConfigError("triform fleet move", [f"--by: {by[0]:g} {by[1]:g} m is not a finite, non-zero move"])
        waypoints, source = np.array([[0.0, 0.0], by]), "triform fleet move"
    else:
        assert path is not None
        waypoints, source = load_path(path), str(path)
    ref = leader_for(fleet, waypoints, speed_mps, source)
    t, why = open_fleet_transport(fleet, connect, 10.0)
    if t is None:
        raise MoveError(why or "no session")
    try:
        columns = (TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:.2f}/{task.total:.2f} m"))
        with Progress(*columns, disable=not show_progress, transient=True) as bar:
            task = bar.add_task(f"leading {fleet.name}", total=ref.length_m)
            return run_move(fleet, ref, t, rate_hz, lambda walked, _: bar.update(task, completed=walked))
    finally:
        t.close()
