"""``triform fleet status``: every robot of a running fleet at a glance, from what its processes publish.

:class:`FleetWatch` takes the agents' and bridges' statuses, the agents' commands and the presence tokens
(:meth:`FleetWatch.attach` subscribes a transport; the ``on_*`` methods are the logic, clock passed in);
:meth:`FleetWatch.rows` says, per robot, the agent's and the bridge's state (stopped and latched shown), the rates
measured between two statuses on the sender's own clock, the command latency and the last command, or that a robot
was not heard. :func:`status_table` draws them with rich.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from agent import codec, keys
from agent.codec import AGENT_STATES, BRIDGE_STATES, AgentStatus, BridgeStatus, ControlVelocity
from agent.errors import CodecError
from agent.transport import Received, Transport

if TYPE_CHECKING:
    from agent.fleetfile import Fleet

NS = 1_000_000_000


@dataclass
class _Heard:
    """The last two statuses of one process: (stamp ns, receipt mono ns, message)."""

    last: tuple[int, int, Any] | None = None
    before: tuple[int, int, Any] | None = None

    def take(self, stamp_ns: int, rx_ns: int, msg: Any) -> None:
        if self.last is not None and stamp_ns <= self.last[0]:
            return  # a straggler or a duplicate
        self.before, self.last = self.last, (stamp_ns, rx_ns, msg)

    def rate(self, count: Callable[[Any], int]) -> float | None:
        """Per second between the last two statuses, on their sender's clock."""
        if self.last is None or self.before is None:
            return None
        dt = (self.last[0] - self.before[0]) / NS
        return (count(self.last[2]) - count(self.before[2])) / dt if dt > 0 else None


@dataclass(frozen=True)
class RobotRow:
    """One robot as :func:`status_table` shows it; ``None``: not heard (within ``heard_s``)."""

    robot: str
    agent: str | None
    bridge: str | None
    latched: bool
    agent_hz: float | None
    cmd_hz: float | None
    odom_hz: float | None
    latency_p50_ms: float | None
    latency_p99_ms: float | None
    command: tuple[float, float] | None
    command_age_s: float | None
    alive: tuple[str, ...]
    version: int | None = None
    """The formation version the agent computes in (0: the fleet file's; ``None``: not heard)."""

    @property
    def heard(self) -> bool:
        return self.agent is not None and self.bridge is not None


class FleetWatch:
    """What a fleet's robots said lately; thread-safe (Zenoh's threads feed it, the table reads it)."""

    def __init__(self, fleet: str, robots: list[str], heard_s: float, mono_ns: Callable[[], int] = time.monotonic_ns):
        self.fleet, self.robots = fleet, list(robots)
        self.heard_ns = int(heard_s * NS)
        self._mono = mono_ns
        self._lock = threading.Lock()
        self._agent = {r: _Heard() for r in self.robots}
        self._bridge = {r: _Heard() for r in self.robots}
        self._command: dict[str, tuple[int, ControlVelocity]] = {}
        self._alive: set[str] = set()

    def attach(self, transport: Transport) -> None:
        """Subscribe ``transport`` to every robot's statuses, commands and presence."""
        for r in self.robots:
            transport.subscribe(keys.agent_status(self.fleet, r), self._decoding(AgentStatus, self.on_agent))
            transport.subscribe(keys.bridge_status(self.fleet, r), self._decoding(BridgeStatus, self.on_bridge))
            transport.subscribe(keys.command(self.fleet, r), self._decoding(ControlVelocity, self.on_command))
        transport.watch_liveliness(keys.all_alive(self.fleet), self.on_alive)

    @staticmethod
    def _decoding(cls: Any, handler: Callable[[Any, int], None]) -> Callable[[Received], None]:
        def on_sample(rx: Received) -> None:
            try:
                msg = codec.decode(rx.payload, cls)
            except CodecError:
                return
            handler(msg, rx.received_ns)

        return on_sample

    def on_agent(self, msg: AgentStatus, rx_ns: int) -> None:
        with self._lock:
            if msg.robot in self._agent:
                self._agent[msg.robot].take(msg.stamp_ns, rx_ns, msg)

    def on_bridge(self, msg: BridgeStatus, rx_ns: int) -> None:
        with self._lock:
            if msg.robot in self._bridge:
                self._bridge[msg.robot].take(msg.stamp_ns, rx_ns, msg)

    def on_command(self, msg: ControlVelocity, rx_ns: int) -> None:
        with self._lock:
            if msg.robot in self._agent:
                self._command[msg.robot] = (rx_ns, msg)

    def on_alive(self, key: str, alive: bool) -> None:
        with self._lock:
            (self._alive.add if alive else self._alive.discard)(key)

    def rows(self) -> list[RobotRow]:
        now = self._mono()

        def fresh(h: _Heard) -> Any:
            return h.last[2] if h.last is not None and now - h.last[1] <= self.heard_ns else None

        out = []
        with self._lock:
            for r in self.robots:
                a, b = fresh(self._agent[r]), fresh(self._bridge[r])
                cmd = self._command.get(r)
                cmd_fresh = cmd is not None and now - cmd[0] <= self.heard_ns
                prefix = f"{self.fleet}/{r}/alive/"
                out.append(
                    RobotRow(
                        robot=r,
                        agent=None if a is None else AGENT_STATES[a.state],
                        bridge=None if b is None else BRIDGE_STATES[b.state],
                        latched=b is not None and b.latched,
                        agent_hz=None if a is None else self._agent[r].rate(lambda m: m.cycles),
                        cmd_hz=None if b is None else self._bridge[r].rate(lambda m: m.cmd_sent),
                        odom_hz=None if b is None else self._bridge[r].rate(lambda m: m.odom_received),
                        latency_p50_ms=None if b is None or not b.latency_p50 else b.latency_p50 * 1e3,
                        latency_p99_ms=None if b is None or not b.latency_p99 else b.latency_p99 * 1e3,
                        command=(cmd[1].ux, cmd[1].uy) if cmd is not None and cmd_fresh else None,
                        command_age_s=(now - cmd[0]) / NS if cmd is not None else None,
                        alive=tuple(sorted(k[len(prefix) :] for k in self._alive if k.startswith(prefix))),
                        version=None if a is None else int(a.version),
                    )
                )
        return out

    def all_heard(self) -> bool:
        return all(row.heard for row in self.rows())


def heard_window(fleet: Fleet) -> float:
    """How long (s) a robot counts as heard after its last status: three status periods, at least 2 s."""
    return max(2.0, 3.0 / fleet.spec.rates.status_hz)


def _num(v: float | None, fmt: str, unit: str = "") -> str:
    return "-" if v is None or not math.isfinite(v) else f"{format(v, fmt)}{unit}"


def status_table(fleet: str, rows: list[RobotRow]) -> Any:
    """A rich table of ``rows``; robots not heard in red."""
    from rich.table import Table

    heard = sum(r.heard for r in rows)
    tab = Table(title=f"fleet {fleet}: {heard} of {len(rows)} robots heard")
    for col in ("robot", "agent", "shape", "bridge", "agent rate", "cmd_vel rate", "odometry", "latency p50/p99",
                "last command (m/s)", "processes"):  # fmt: skip
        tab.add_column(col)
    for r in rows:
        bridge = "[red]not heard[/red]" if r.bridge is None else r.bridge
        if r.latched:
            bridge = f"[bold red]{bridge} (latched)[/bold red]"
        elif r.bridge in ("stopped", "no_stop_channel", "cmd_vel_refused"):
            bridge = f"[red]{bridge}[/red]"
        command = "-"
        if r.command is not None:
            command = f"({r.command[0]:+.3f}, {r.command[1]:+.3f})"
        elif r.command_age_s is not None:
            command = f"none for {r.command_age_s:.1f} s"
        tab.add_row(
            r.robot,
            "[red]not heard[/red]" if r.agent is None else r.agent,
            "-" if r.version is None else f"v{r.version}",
            bridge,
            _num(r.agent_hz, ".1f", " Hz"),
            _num(r.cmd_hz, ".1f", " Hz"),
            _num(r.odom_hz, ".1f", " Hz"),
            f"{_num(r.latency_p50_ms, '.1f')} / {_num(r.latency_p99_ms, '.1f')} ms",
            command,
            ", ".join(r.alive) or "[red]none[/red]",
        )
    return tab
