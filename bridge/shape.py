"""``triform fleet shape``: move a running fleet to another formation of the same robots, live.

The operator's formation goes out as a :class:`~agent.codec.FormationShape` on ``FLEET/_ops/shape`` with a version
one above the fleet's current (the fleet file's formation is version 0; the current one is the highest of what
``triform router --fleet`` keeps and what the agents report). It is validated here first, exactly as every agent
and the router validate it (:meth:`agent.fleetfile.Fleet.reshaped`): a formation that is not one the fleet may
take is refused before anything is put. The command repeats the shape until every agent's status reports the
version, or the timeout passes, then names the robots that did not.

The transition (:meth:`agent.node.AgentCore.on_shape`): an agent computes in one version at a time and switches
when it takes the operator's shape; every relative position it sends carries its version, and a neighbour's
message of another version is treated as absent (the agent says zero, counted as ``version_mismatch``) until
that neighbour has switched too. The safety filter keeps every nearby robot whatever its version.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from agent import codec, keys
from agent.codec import AgentStatus, FormationShape
from agent.errors import CodecError, ConfigError, TriformError
from agent.fleetfile import Fleet, resolve_formation
from agent.formation import Formation
from agent.transport import Received, Transport

REPEAT_S = 0.25
"""The shape is put again this often (s) until every agent reports its version."""
LATCH_QUERY_S = 2.0


class ShapeError(TriformError):
    """The shape was refused, or could not be put on the network."""


def checked_shape(fleet: Fleet, formation: str) -> Formation:
    """The formation ``formation`` names (a path or a name in ``configs/formations``), validated for ``fleet`` as
    its agents validate it; :class:`ShapeError` of one line saying why not."""
    from agent.errors import FormationError

    try:
        f = resolve_formation(formation, formation)
        return fleet.reshaped(f.to_spec(), formation).formation
    except (ConfigError, FormationError) as err:
        raise ShapeError(f"{formation}: refused, nothing sent: {'; '.join(err.problems)}") from None


@dataclass
class ShapeResult:
    """What came of one reshape: the version, the agents that report it, those that did not, those that refused."""

    version: int
    acknowledged: dict[str, AgentStatus] = field(default_factory=dict)
    missing: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    sent_mono_ns: int = 0
    """``time.monotonic_ns()`` of the first put."""
    acked_mono_ns: int = 0
    """``time.monotonic_ns()`` when the last agent reported the version (0: not every one did)."""
    puts: int = 0
    dropped: int = 0
    """Statuses that did not decode or named no robot of the fleet."""

    @property
    def ok(self) -> bool:
        return not self.missing


class ShapeChannel:
    """An operator's end of ``FLEET/_ops/shape`` on an open transport: learn the current version, put a shape, wait
    for every agent's status to report it."""

    def __init__(self, fleet: Fleet, transport: Transport) -> None:
        self.fleet, self.t = fleet, transport
        self._pub = transport.publisher(keys.shape(fleet.name))
        self._cond = threading.Condition()
        self._latest: dict[str, AgentStatus] = {}
        self._first: dict[str, int] = {}
        """Each agent's ``shape_refused`` when first heard (a rise after the put is a refusal of it)."""
        self.dropped = 0
        for r in fleet.robot_names:
            transport.subscribe(keys.agent_status(fleet.name, r), self._on_status)

    def _on_status(self, rx: Received) -> None:
        try:
            st = codec.decode(rx.payload, AgentStatus)
            if st.robot not in self.fleet.robot_names or keys.agent_status(self.fleet.name, st.robot) != rx.key:
                raise CodecError(f"status of {st.robot!r} on {rx.key}")
        except CodecError:
            with self._cond:
                self.dropped += 1
            return
        with self._cond:
            self._first.setdefault(st.robot, st.shape_refused)
            self._latest[st.robot] = st
            self._cond.notify_all()

    def listened(self) -> bool:
        """An agent (or the router's latch) listens on the shape key."""
        return self._pub.matching()

    def current_version(self, wait_s: float) -> int:
        """The fleet's version: the highest of the router's latch and the agents' statuses heard within ``wait_s``
        (s; until every agent was heard)."""
        latched = 0
        for rx in self.t.query(keys.shape(self.fleet.name), LATCH_QUERY_S):
            try:
                latched = max(latched, codec.decode(rx.payload, FormationShape).version)
            except CodecError:
                self.dropped += 1
        end = time.monotonic() + wait_s
        with self._cond:
            while len(self._latest) < len(self.fleet.robot_names) and (left := end - time.monotonic()) > 0:
                self._cond.wait(left)
            return max([latched, *(st.version for st in self._latest.values())])

    def send(self, formation: Formation, version: int, timeout_s: float) -> ShapeResult:
        """Put ``formation`` as ``version`` every :data:`REPEAT_S` until every agent reports it or ``timeout_s``."""
        raw = codec.encode(FormationShape(time.time_ns(), version, json.dumps(formation.to_spec())))
        res = ShapeResult(version)
        end = time.monotonic() + timeout_s
        next_put = 0.0
        robots = self.fleet.robot_names
        while True:
            now = time.monotonic()
            if now >= next_put:
                if not res.puts:
                    res.sent_mono_ns = time.monotonic_ns()
                self._pub.put(raw)
                res.puts += 1
                next_put = now + REPEAT_S
            with self._cond:
                acked = {r: st for r, st in self._latest.items() if st.version == version}
                if len(acked) == len(robots):
                    res.acked_mono_ns = time.monotonic_ns()
                    break
                if now >= end:
                    break
                self._cond.wait(max(0.0, min(next_put, end) - time.monotonic()))
        with self._cond:
            res.refused = [
                r for r, st in self._latest.items() if r not in acked and st.shape_refused > self._first.get(r, 0)
            ]
            res.dropped = self.dropped
        res.acknowledged = acked
        res.missing = [r for r in robots if r not in acked]
        return res


def reshape(
    fleet: Fleet, formation: Formation, transport: Transport, version: int | None, timeout_s: float, wait_s: float
) -> ShapeResult:
    """Put ``formation`` to the running ``fleet`` as ``version`` (default: one above the current) and wait for
    every agent; :class:`ShapeError` when no agent listens or ``version`` is not above the current."""
    ch = ShapeChannel(fleet, transport)
    deadline = time.monotonic() + wait_s
    while not ch.listened():
        if time.monotonic() > deadline:
            raise ShapeError(f"fleet {fleet.name!r}: no agent listens after {wait_s:g} s; is the fleet running?")
        time.sleep(0.05)
    current = ch.current_version(wait_s)
    if version is None:
        version = current + 1
    elif version <= current:
        raise ShapeError(f"--version {version}: refused, nothing sent: the fleet is at version {current} already")
    if version > codec.UINT32_MAX:
        raise ShapeError(f"version {version}: above {codec.UINT32_MAX}")
    return ch.send(formation, version, timeout_s)


def shape_main(
    fleet_name: str, formation: str, connect: list[str] | None, version: int | None, timeout_s: float
) -> tuple[Fleet, Formation, ShapeResult]:
    """``triform fleet shape``: validate (before any session opens), connect, reshape."""
    from agent.fleetfile import load_fleet
    from bridge.ops_cli import open_fleet_transport

    fleet = load_fleet(fleet_name)
    shape = checked_shape(fleet, formation)
    t, why = open_fleet_transport(fleet, connect, 10.0)
    if t is None:
        raise ShapeError(why or "no session")
    try:
        return fleet, shape, reshape(fleet, shape, t, version, timeout_s, wait_s=10.0)
    finally:
        t.close()


def summary(res: ShapeResult) -> dict[str, Any]:
    """The result as a report (``--report``)."""
    took = (res.acked_mono_ns - res.sent_mono_ns) / 1e9 if res.acked_mono_ns else None
    return {
        "version": res.version,
        "acknowledged": sorted(res.acknowledged),
        "missing": res.missing,
        "refused": res.refused,
        "puts": res.puts,
        "acknowledged_after_s": took,
        "dropped": res.dropped,
    }
