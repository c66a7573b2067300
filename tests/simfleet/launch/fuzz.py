"""Hostile payloads for every key agents and bridges subscribe to, and what each must be counted as.

:func:`targets` lists the keys of a fleet that an agent or a bridge reads (an agent with the safety filter on
hears ``FLEET/ROBOT/rel/in/*``: every robot's relay, an unknown sender's and its own), :func:`payloads` the
payloads of one round for one key, each with the counter it must land in. The kinds are those of issue 10:
random bytes, truncated CDR, NaN and inf, 1e308, a finite position 1 km away, wrong names and types, 1 MB
payloads, a 2038 stamp, operator shapes that are no formation of the fleet (JSON nested 90 000 deep among them);
each is refused by decoding (``malformed``), by its bounds (``out_of_bounds``), by its stamp
(``stamp_out_of_window``), by its key (``unknown_senders``) or by the fleet's validation (``shape_refused``), and
nothing else moves.

A stamp can only be judged against a clock offset measured on real messages: 2038 goes to streams that have
one (the own control point, a neighbour, the command, the odometry), not to robots that may never have been in
range. Nothing here depends on the rate of real traffic: decoding and bounds come before rate limiting, and at
most one message per stream per round reaches the clock check.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent import codec, keys
from agent.codec import (
    OPS_ACTIONS,
    OPS_RESUME,
    OPS_STOP,
    ControlPoint,
    ControlVelocity,
    FormationShape,
    LeaderVelocity,
    Odometry2D,
    OperatorCommand,
    RelativePosition,
)
from agent.defaults import NS
from agent.errors import CodecError
from agent.fleetfile import Fleet

YEAR_2038_NS = 2_145_000_000 * NS
FORGED_SEQ = 2**31
"""Ahead of any real sequence number of these runs: a forged message is judged on its stamp and values."""
MB = 1 << 20
UNKNOWN = "intruder"
"""A sender that is no robot of the fleet."""
LEADER = "_leader"
"""The stream of the virtual leader's velocity in an agent."""

MALFORMED, OUT_OF_BOUNDS, STAMP, UNKNOWN_SENDER, IGNORED, SHAPE_REFUSED = (
    "malformed",
    "out_of_bounds",
    "stamp_out_of_window",
    "unknown_senders",
    "ignored",
    "shape_refused",
)
TRACK_REFUSALS = ("stamp_out_of_window", "out_of_bounds", "out_of_order")
"""A stream's refusal counters that real traffic of an undisturbed run leaves at zero. ``late``,
``rate_limited`` and ``implausible_motion`` are not among them: a process stalled by a loaded machine is handed
a backlog at once (:mod:`agent.peers`), whose late messages may re-anchor the clock estimate (``clock_jumps``),
after which the next position can be farther from the last accepted one than the time between their receipts
allows. No injected payload is meant for them, and each one is found in the counter it is meant for."""


@dataclass(frozen=True)
class Target:
    """One key: the process reading it, the stream (an agent's peer; a bridge's ``commands`` or ``odometry``)
    its messages land in (``None``: refused or ignored by its key alone), what it carries, and whether that
    stream has a measured clock offset by the time the robots move."""

    key: str
    process: str
    stream: str | None
    typename: str
    robot: str
    sender: str
    clocked: bool
    role: str
    """``pose``, ``neighbour``, ``peer``, ``unknown``, ``own``, ``command``, ``odometry``, or one of the operator's
    keys every agent (``leader``, ``shape``) or every bridge (``estop``) reads."""
    also: tuple[str, ...] = ()
    """The other processes reading the same key (the operator's keys are the fleet's, not one robot's)."""


def targets(fleet: Fleet) -> list[Target]:
    """Every key an agent or a bridge of ``fleet`` subscribes to (simulated network, safety filter on)."""
    assert fleet.spec.network.emulated and fleet.spec.safety.enabled
    f = fleet.name
    out: list[Target] = []
    rel = RelativePosition.TYPENAME
    for r in fleet.robot_names:
        agent, bridge, nbrs = f"agent-{r}", f"bridge-{r}", fleet.neighbours(r)
        out.append(Target(keys.pose(f, r), agent, r, ControlPoint.TYPENAME, r, r, True, "pose"))
        for n in fleet.robot_names:
            if n != r:
                role = "neighbour" if n in nbrs else "peer"
                out.append(Target(keys.rel_in(f, r, n), agent, n, rel, r, n, n in nbrs, role))
        out.append(Target(keys.rel_in(f, r, UNKNOWN), agent, None, rel, r, UNKNOWN, False, "unknown"))
        out.append(Target(keys.rel_in(f, r, r), agent, None, rel, r, r, False, "own"))
        out.append(Target(keys.command(f, r), bridge, "commands", ControlVelocity.TYPENAME, r, r, True, "command"))
        out.append(Target(keys.odom(r), bridge, "odometry", codec.ODOMETRY, r, r, True, "odometry"))
    agents = tuple(f"agent-{r}" for r in fleet.robot_names)
    bridges = tuple(f"bridge-{r}" for r in fleet.robot_names)
    # No real leader or operator speaks in these runs: nothing anchors a clock offset for them (not clocked).
    lead, stop = LeaderVelocity.TYPENAME, OperatorCommand.TYPENAME
    out.append(Target(keys.leader(f), agents[0], LEADER, lead, "", keys.OPS, False, "leader", agents[1:]))
    out.append(Target(keys.operator_command(f), bridges[0], None, stop, "", keys.OPS, False, "estop", bridges[1:]))
    shape = FormationShape.TYPENAME
    out.append(Target(keys.shape(f), agents[0], None, shape, "", keys.OPS, False, "shape", agents[1:]))
    return out


def _message(t: Target, frame: str, stamp_ns: int, /, **values: Any) -> bytes:
    """A well-formed message for ``t`` (its sender, its frame) with ``values`` changed."""
    if t.role == "pose":
        d: dict[str, Any] = {"robot": t.sender, "frame": frame, "x": 0.5, "y": 0.0, "heading": 0.0}
        return codec.encode(ControlPoint(stamp_ns=stamp_ns, seq=FORGED_SEQ, **{**d, **values}))
    if t.role == "command":
        d = {"robot": t.sender, "frame": frame, "pose_seq": 0, "state": codec.STATE_RUNNING, "ux": 0.1, "uy": 0.0}
        return codec.encode(ControlVelocity(stamp_ns=stamp_ns, seq=FORGED_SEQ, **{**d, **values}))
    if t.role == "leader":
        d = {"frame": frame, "vx": 0.0, "vy": 0.0}
        return codec.encode(LeaderVelocity(stamp_ns=stamp_ns, seq=FORGED_SEQ, **{**d, **values}))
    if t.role == "shape":
        return codec.encode(FormationShape(stamp_ns=stamp_ns, **{"version": FORGED_SEQ, "formation": "{}", **values}))
    if t.role == "estop":
        return codec.encode(OperatorCommand(stamp_ns=stamp_ns, seq=FORGED_SEQ, **{"action": OPS_RESUME, **values}))
    if t.role == "odometry":
        d = {"x": 0.0, "y": 0.0, "yaw": 0.0, "linear_x": 0.0, "angular_z": 0.0}
        return codec.encode_odometry(
            Odometry2D(stamp_ns=stamp_ns, frame_id=f"{t.robot}/odom", child_frame_id=f"{t.robot}/base_footprint",
                       **{**d, **values})
        )  # fmt: skip
    d = {"sender": t.sender, "reference": frame, "x": 0.5, "y": 0.0}
    return codec.encode(RelativePosition(stamp_ns=stamp_ns, seq=FORGED_SEQ, **{**d, **values}))


def payloads(t: Target, frame: str, rng: np.random.Generator, big: bool) -> list[tuple[str, bytes]]:
    """One round of hostile payloads for ``t``: (the counter each must land in, the payload). ``big`` adds the
    1 MB ones."""
    now = time.time_ns()
    if t.role == "unknown":
        return [(UNKNOWN_SENDER, _message(t, frame, now)), (UNKNOWN_SENDER, rng.bytes(48))]
    if t.role == "own":
        return [(IGNORED, _message(t, frame, YEAR_2038_NS)), (IGNORED, rng.bytes(48))]
    good = _message(t, frame, now)
    garbage = [b"", rng.bytes(48), b"\x00\x01\x00\x00" + rng.bytes(64), good[: len(good) // 2]]
    out = [(MALFORMED, raw) for raw in garbage]
    other = "tb3_other" if t.sender != "tb3_other" else "tb3_else"
    if t.role == "estop":
        # a well-formed stop or resume is obeyed by design (the deploy's access control keeps it the operator's)
        out += [
            (MALFORMED, _message(t, frame, now, action=len(OPS_ACTIONS))),
            (MALFORMED, _message(t, frame, now, action=255)),
            (MALFORMED, codec.encode(LeaderVelocity(frame, now, 1, 0.0, 0.0))),
            (MALFORMED, codec.encode_cmd_vel("Twist", 0.1, 0.1)),
        ]
        return out + ([(MALFORMED, rng.bytes(MB))] if big else [])
    if t.role == "shape":
        # a valid formation of a higher version would reshape the fleet, as `triform fleet shape` does: refusals,
        # and a valid one of version 0 (the fleet's own), which is a repeat
        four = {"agents": 4, "delta": 0.2, "targets": [[0, 0], [1, 0], [1, 1], [0, 1]]}
        out += [
            (SHAPE_REFUSED, _message(t, frame, now, formation="not json")),
            (SHAPE_REFUSED, _message(t, frame, now, formation='["a", "list"]')),
            (SHAPE_REFUSED, _message(t, frame, now, formation=json.dumps({**four, "delta": -1.0}))),
            (SHAPE_REFUSED, _message(t, frame, now, formation=json.dumps({**four, "targets": [[1e308, 0.0]] * 4}))),
            (SHAPE_REFUSED, _message(t, frame, now, formation=json.dumps({"agents": 4, "edges": []}))),
            (SHAPE_REFUSED, _message(t, frame, now, formation="[" * 90_000 + "]" * 90_000)),
            (IGNORED, _message(t, frame, now, version=0, formation="{}")),
            (MALFORMED, codec.encode(OperatorCommand(now, OPS_STOP, 1))),
        ]
        return out + (
            [(MALFORMED, rng.bytes(MB)), (MALFORMED, _message(t, frame, now, formation="x" * MB))] if big else []
        )
    if t.role == "leader":
        # an in-bounds velocity would move the formation, as `triform fleet move` does: only refusals here
        out += [
            (MALFORMED, _message(t, frame, now, vx=math.nan)),
            (MALFORMED, _message(t, frame, now, vy=-math.inf)),
            (MALFORMED, _message(t, frame, now, frame="elsewhere")),
            (MALFORMED, codec.encode(OperatorCommand(now, OPS_STOP, 1))),
            (OUT_OF_BOUNDS, _message(t, frame, now, vx=1e308)),
            (OUT_OF_BOUNDS, _message(t, frame, now, vy=50.0)),
        ]
        return out + ([(MALFORMED, rng.bytes(MB)), (MALFORMED, _message(t, frame, now, frame="x" * MB))] if big else [])
    if t.role == "odometry":
        out += [
            (MALFORMED, _message(t, frame, now, x=math.nan)),
            (MALFORMED, _message(t, frame, now, linear_x=math.inf)),
            (MALFORMED, codec.encode_cmd_vel("Twist", 0.1, 0.1)),
            (MALFORMED, codec.encode(ControlPoint(t.robot, frame, now, 1, 0.0, 0.0, 0.0))),
            (OUT_OF_BOUNDS, _message(t, frame, now, x=1e308)),
            (OUT_OF_BOUNDS, _message(t, frame, now, x=1000.0)),
            (OUT_OF_BOUNDS, _message(t, frame, now, linear_x=50.0)),
            (OUT_OF_BOUNDS, _message(t, frame, now, angular_z=100.0)),
        ]
        if big:
            out.append((MALFORMED, rng.bytes(MB)))
    else:
        name = "sender" if t.typename == RelativePosition.TYPENAME else "robot"
        frame_field = "reference" if name == "sender" else "frame"
        first, second = ("ux", "uy") if t.role == "command" else ("x", "y")
        out += [
            (MALFORMED, _message(t, frame, now, **{first: math.nan})),
            (MALFORMED, _message(t, frame, now, **{second: -math.inf})),
            (MALFORMED, _message(t, frame, now, **{name: other})),
            (MALFORMED, _message(t, frame, now, **{frame_field: "elsewhere"})),
            (MALFORMED, codec.encode_cmd_vel("TwistStamped", 0.1, 0.1, now, "x")),
            (MALFORMED, codec.encode_odometry(Odometry2D(0.0, 0.0, 0.0, 0.0, 0.0, now))),
            (OUT_OF_BOUNDS, _message(t, frame, now, **{first: 1e308})),
        ]  # fmt: skip
        if t.role == "command":
            out += [
                (OUT_OF_BOUNDS, _message(t, frame, now, ux=2e6)),
                (OUT_OF_BOUNDS, _message(t, frame, now, state=codec.STATE_STALE)),
            ]
        else:
            too_fast = {"heading": 4.0} if t.role == "pose" else {"vx": 50.0}  # beyond pi; beyond its model
            out += [
                (OUT_OF_BOUNDS, _message(t, frame, now, x=1000.0)),
                (OUT_OF_BOUNDS, _message(t, frame, now, **too_fast)),
            ]
        if big:
            out += [(MALFORMED, rng.bytes(MB)), (MALFORMED, _message(t, frame, now, **{name: "x" * MB}))]
    if t.clocked:
        out.append((STAMP, _message(t, frame, YEAR_2038_NS)))
    return out


class Ledger:
    """What was injected: per (process, stream or ``None``, counter) and per key what the recorder can decode."""

    def __init__(self) -> None:
        self.counted: Counter[tuple[str, str | None, str]] = Counter()
        self.decodable: Counter[str] = Counter()
        self.unreported: Counter[str] = Counter()
        """Per process, what its status message does not count (a bridge's operator_malformed is in its report)."""
        self.sent = 0

    def add(self, t: Target, kind: str, raw: bytes) -> None:
        self.sent += 1
        if kind != IGNORED:
            for process in (t.process, *t.also):
                self.counted[(process, t.stream if kind not in (MALFORMED, UNKNOWN_SENDER) else None, kind)] += 1
                self.unreported[process] += t.role == "estop"
        try:
            codec.deserialize(raw, t.typename)
        except CodecError:
            return
        self.decodable[t.key] += 1

    def total(self, process: str) -> int:
        """What ``process``'s status will have counted as refused once it has taken all that was injected."""
        return sum(n for (p, _, _), n in self.counted.items() if p == process) - self.unreported[process]

    def check(self, reports: dict[str, dict[str, Any]], fleet: Fleet) -> None:
        """Every process counted exactly what was injected into it, per kind and stream, and nothing else."""
        for r in fleet.robot_names:
            agent, bridge = reports[f"agent-{r}"], reports[f"bridge-{r}"]
            a, b = f"agent-{r}", f"bridge-{r}"
            assert agent["counters"]["malformed"] == self.counted[(a, None, MALFORMED)], (r, agent["counters"])
            assert agent["counters"]["unknown_senders"] == self.counted[(a, None, UNKNOWN_SENDER)], r
            assert agent["counters"]["shape_refused"] == self.counted[(a, None, SHAPE_REFUSED)], r
            assert agent["version"] == 0 and agent["counters"]["reshapes"] == 0, r  # no shape was ever taken
            assert "invalid" not in agent["counters"]["state_cycles"], (r, agent["counters"]["state_cycles"])
            for peer, c in agent["peers"].items():
                want = {k: self.counted[(a, peer, k)] for k in TRACK_REFUSALS}
                assert {k: c[k] for k in TRACK_REFUSALS} == want, (a, peer, c)
            # the leader's track is in the agent's totals, beside its peers'
            leader_oob = agent["counters"]["out_of_bounds"] - sum(c["out_of_bounds"] for c in agent["peers"].values())
            assert leader_oob == self.counted[(a, LEADER, OUT_OF_BOUNDS)], (r, agent["counters"])
            c = bridge["counters"]
            assert c["operator_commands"] == 0, (r, c)  # no stop or resume was ever decoded from the garbage
            malformed = c["commands_malformed"] + bridge["link"]["odom_malformed"] + c["operator_malformed"]
            assert malformed == self.counted[(b, None, MALFORMED)], (r, bridge["counters"], bridge["link"])
            for stream in ("commands", "odometry"):
                c = bridge[stream]
                want = {k: self.counted[(b, stream, k)] for k in TRACK_REFUSALS}
                assert {k: c[k] for k in TRACK_REFUSALS} == want, (b, stream, c)
                assert c["accepted"] > 20, (b, stream, c)
            assert agent["counters"]["callback_errors"] == bridge["counters"]["callback_errors"] == 0


def cmd_vel_in_bag(bag: Path, fleet: Fleet) -> dict[str, list[tuple[float, float]]]:
    """Every cmd_vel the bag holds, per robot, as (v m/s, w rad/s)."""
    from rosbags.rosbag2 import Reader

    kinds = {f"/{keys.cmd_vel(r.name)}": (r.name, r.cmd_vel) for r in fleet.spec.robots}
    out: dict[str, list[tuple[float, float]]] = {r: [] for r in fleet.robot_names}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic in kinds]
        for conn, _t, raw in reader.messages(connections=conns):
            robot, kind = kinds[conn.topic]
            cmd = codec.decode_cmd_vel(raw, kind)
            out[robot].append((cmd.linear_x, cmd.angular_z))
    return out


def assert_cmd_vel_within_limits(bag: Path, fleet: Fleet) -> int:
    """No cmd_vel of the run was non-finite or beyond its robot's limits; the number checked."""
    n = 0
    for robot, cmds in cmd_vel_in_bag(bag, fleet).items():
        v_max, w_max = fleet.limits(robot)
        for v, w in cmds:
            assert math.isfinite(v) and math.isfinite(w) and abs(v) <= v_max + 1e-9 and abs(w) <= w_max + 1e-9, (
                robot, v, w
            )  # fmt: skip
        n += len(cmds)
    return n


def largest_command_m_s(fleet: Fleet, robot: str) -> float:
    """The largest |u| (m/s) the law gives ``robot`` along the ``triform sim`` twin of ``fleet``."""
    from agent.law import fleet_field, plan
    from simfleet.launch.cli import sim_twin

    g, i = plan(fleet.formation.law_graph()), fleet.index(robot)
    return max(float(np.hypot(*fleet_field(p, g)[i])) for p in sim_twin(fleet, 30.0).points)
