"""``triform guard``: one robot's guard, which holds the robot at zero velocity while its bridge is gone.

A TurtleBot3 keeps its last command for ever, and the bridge is what sends it zero when anything upstream goes
quiet; a bridge that dies (SIGKILL, a crash, the OOM killer) sends nothing more, and the robot drives on. The
guard is a separate, small process beside the bridge (same machine, same fleet file, same router): it watches
the bridge's liveliness token (``FLEET/ROBOT/alive/bridge``) and, while the token is absent, opens a robot link
of its own with the bridge's backend settings and sends zero velocity every bridge tick (``rates.bridge_hz``),
by the path the bridge would use (DDS on the robot's LAN or loopback, or the robot's Zenoh keys through the
router the bridge is connected to), which does not need the dead process. When the token returns, the guard
closes its link, so while the bridge is alive the robot's graph holds no second publisher of ``cmd_vel``.

The token's subscription is the fast path; every ``RECHECK_S`` the guard also asks the network whether the token
is there, and answers that disagree ``RECHECK_CONFIRM`` times in a row (with no news from the subscription
meanwhile) win: a single answer can race a token's declaration or deletion through the router. A
subscription that was told of the token after its deletion (a late history answer racing the deletion, as a
restarted guard can see) would otherwise leave the robot unguarded until the bridge returned.

A guard that starts and never sees a bridge holds the robot at zero after ``timeouts.command_s``: a robot is
not to move with no bridge running. The guard sends nothing else, ever: its own death changes nothing for the
robot. What it cannot cover (the router the bridge and the guard both use dying, with a Zenoh backend on the
base station) is in ``docs/runtime.md``.

:class:`GuardCore` is the decision, without I/O (the clock is passed in); :class:`GuardNode` the process.
"""

from __future__ import annotations

import importlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from agent.cli_options import (
    ConnectOption,
    FleetOption,
    Hosted,
    ReportDirOption,
    ReportOption,
    RobotRouterOption,
    hosted_robots,
)
from agent.fleetfile import Fleet
from agent.runner import Periodic
from agent.transport import Transport
from bridge.errors import LinkError
from bridge.link import BACKEND_MODULES, LinkSettings, RobotLink, VelocityCommand, shares_session

log = logging.getLogger(__name__)

NS = 1_000_000_000
RECHECK_S = 0.5
"""Period (s) of the guard's liveliness query that checks its subscription's word on the bridge's token."""
RECHECK_TIMEOUT_S = 0.5
"""How long (s) that query waits for an answer."""
RECHECK_CONFIRM = 2
"""Consecutive disagreeing rechecks (with the subscription silent) before the recheck's word replaces it."""
GUARD_NODE = "triform_guard"
"""The guard link's node name on ``rmw_zenoh`` (the bridge's is ``triform_bridge``)."""


@dataclass
class GuardCounters:
    """What a guard did: times the bridge's token vanished, ticks it held the robot, zero commands sent."""

    bridge_appeared: int = 0
    bridge_lost: int = 0
    holds: int = 0
    """Episodes of holding the robot at zero (each opens the link once)."""
    zero_sent: int = 0
    link_opens: int = 0
    link_errors: int = 0
    rechecks: int = 0
    recheck_corrections: int = 0
    """Times the rechecks' answer replaced the subscription's word (``RECHECK_CONFIRM`` disagreeing in a row)."""
    recheck_doubts: int = 0
    """Rechecks that disagreed with the subscription's word but not yet often enough in a row to replace it."""
    recheck_unanswered: int = 0
    """Rechecks that got no answer within ``RECHECK_TIMEOUT_S`` (left out: silence is not absence)."""


class GuardCore:
    """Whether the robot must be held at zero now, from the bridge's presence (its liveliness token).

    Hold while the token is absent; before it was ever seen, only once ``startup_s`` (s) have passed since the
    guard started (its liveliness query may take a moment to answer). ``mono_ns`` is a monotonic clock (ns).
    Thread-safe: :meth:`on_bridge` runs on Zenoh's threads, :meth:`holding` on the guard's timer.
    """

    def __init__(self, startup_s: float, mono_ns: Callable[[], int]) -> None:
        self._mono = mono_ns
        self._startup_ns = int(startup_s * NS)
        self._started_ns = mono_ns()
        self._lock = threading.Lock()
        self._present = False
        self._seen = False
        self._events = 0
        self._disagreeing = 0
        self.counters = GuardCounters()

    def on_bridge(self, alive: bool) -> None:
        """The subscription: the bridge's token appeared (``alive``) or vanished."""
        with self._lock:
            self._events += 1
            self._disagreeing = 0
            self._set(alive)

    def _set(self, alive: bool) -> None:
        if alive and not self._present:
            self.counters.bridge_appeared += 1
        elif not alive and self._present:
            self.counters.bridge_lost += 1
        self._present = alive
        self._seen = self._seen or alive

    def recheck_started(self) -> int:
        """Call before asking whether the token is there; pass the result to :meth:`on_recheck`."""
        with self._lock:
            return self._events

    def on_recheck(self, alive: bool, started: int) -> bool:
        """The query begun at ``started`` (:meth:`recheck_started`) found the token (``alive``) or not. It replaces
        the subscription's word once ``RECHECK_CONFIRM`` answers in a row disagreed with it while the subscription
        said nothing (else its news is the newer); ``True`` when it did."""
        with self._lock:
            self.counters.rechecks += 1
            if self._events != started or alive == self._present:
                self._disagreeing = 0
                return False
            self._disagreeing += 1
            if self._disagreeing < RECHECK_CONFIRM:
                self.counters.recheck_doubts += 1
                return False
            self._disagreeing = 0
            self.counters.recheck_corrections += 1
            self._set(alive)
            return True

    def on_unanswered(self) -> None:
        """A recheck that got no answer: counted, and the subscription's word stands."""
        with self._lock:
            self.counters.recheck_unanswered += 1

    @property
    def bridge_present(self) -> bool:
        with self._lock:
            return self._present

    def holding(self) -> bool:
        """``True`` while the robot must get zero from the guard."""
        with self._lock:
            if self._present:
                return False
            return self._seen or self._mono() - self._started_ns >= self._startup_ns


class GuardNode:
    """The guard process: a Zenoh session watching the bridge's token, a robot link opened only while holding."""

    def __init__(
        self,
        fleet: Fleet,
        robot: str,
        transport: Transport,
        open_link: Callable[[str, LinkSettings], RobotLink] | None = None,
    ) -> None:
        from agent import keys
        from bridge.link import fleet_link_settings
        from bridge.link import open_link as default_open_link

        entry = fleet.robot(robot)
        s = fleet.spec
        self.fleet, self.robot, self.t = fleet.name, robot, transport
        self.backend = entry.backend
        self.settings = fleet_link_settings(fleet, robot, transport.session, node_name=GUARD_NODE)
        self._open_link = open_link or default_open_link
        # import the backend and build the message types now, not when the bridge has just died (both take long)
        module = BACKEND_MODULES.get(self.backend)
        if module is not None:
            try:
                importlib.import_module(module)
            except ImportError as exc:
                raise LinkError(f"{robot}: backend {self.backend!r} is not available ({exc})") from None
        from agent import codec

        codec.encode_cmd_vel(entry.cmd_vel_guess, 0.0, 0.0)
        self.link: RobotLink | None = None
        self._link_totals: dict[str, int] = {}
        self.core = GuardCore(s.timeouts.command_s, time.monotonic_ns)
        bridge_key = keys.bridge_alive(fleet.name, robot)

        def on_alive(key: str, alive: bool) -> None:
            if key == bridge_key:
                self.core.on_bridge(alive)

        transport.watch_liveliness(bridge_key, on_alive)
        self.bridge_key = bridge_key
        transport.token(keys.guard_alive(fleet.name, robot))
        self.loop = Periodic(s.rates.bridge_hz)
        self.started = time.monotonic()

    def tick(self) -> None:
        """Hold the robot at zero while the bridge is gone (opening the link first); close the link once it is back."""
        if not self.core.holding():
            self._close_link()
            return
        if self.link is None:
            try:
                self.link = self._open_link(self.backend, self.settings)
            except LinkError as exc:
                self.core.counters.link_errors += 1
                if self.core.counters.link_errors <= 5:
                    log.error("%s: the guard cannot open its robot link: %s", self.robot, exc)
                return
            self.core.counters.link_opens += 1
            self.core.counters.holds += 1
        self.link.send_velocity(VelocityCommand(0.0, 0.0, None, f"{self.robot}/base_footprint"))
        self.core.counters.zero_sent += 1

    def _close_link(self) -> None:
        link, self.link = self.link, None
        if link is None:
            return
        for k, v in link.stats.snapshot().items():
            self._link_totals[k] = self._link_totals.get(k, 0) + v
        link.close()

    def recheck(self) -> None:
        """Ask the network whether the bridge's token is there, and correct the subscription's word if it is wrong."""
        started = self.core.recheck_started()
        alive = self.t.liveliness_present(self.bridge_key, RECHECK_TIMEOUT_S)
        if alive is None:  # no answer (a loaded router): neither word, the subscription's stands
            self.core.on_unanswered()
            return
        if self.core.on_recheck(alive, started):
            state = "there" if alive else "gone"
            log.warning("%s: the bridge's token is %s, not as its subscription said", self.robot, state)

    def _recheck_loop(self, stop: threading.Event) -> None:
        while not stop.wait(RECHECK_S):
            try:
                self.recheck()
            except Exception as exc:  # a session closing under the query; the subscription still holds the robot
                log.debug("%s: recheck failed: %s", self.robot, exc)

    def run(self, stop: threading.Event, duration_s: float | None = None) -> None:
        """Tick at ``bridge_hz`` until ``stop``; a guard stopping while it holds the robot sends zero a last time.

        The recheck (every ``RECHECK_S``) runs on a thread of its own, so a slow answer never delays a zero.
        """
        done = threading.Event()
        checker = threading.Thread(target=self._recheck_loop, args=(done,), name=f"recheck {self.robot}", daemon=True)
        checker.start()
        try:
            self.loop.run(lambda n: self.tick(), stop, duration_s)
        finally:
            done.set()
            checker.join(RECHECK_TIMEOUT_S + 1.0)
        if self.link is not None:
            self.link.send_velocity(VelocityCommand(0.0, 0.0, None, f"{self.robot}/base_footprint"))
            self.core.counters.zero_sent += 1

    def link_stats(self) -> dict[str, int]:
        """The counters of every link the guard opened, summed."""
        out = dict(self._link_totals)
        if self.link is not None:
            for k, v in self.link.stats.snapshot().items():
                out[k] = out.get(k, 0) + v
        return out

    def close(self) -> None:
        self._close_link()

    def report(self) -> dict[str, Any]:
        from agent.process import cpu_seconds
        from bridge.link import zenoh_published

        link = self.link_stats()
        published = self.t.published()
        published.update(zenoh_published(self.backend, self.robot, link.get("cmd_sent", 0)))
        return {
            "role": "guard",
            "robot": self.robot,
            "published": published,
            "received": self.t.received(),
            "link": link,
            "counters": vars(self.core.counters).copy(),
            "loop": self.loop.stats.as_dict(),
            "cpu_s": cpu_seconds(),
            "wall_s": time.monotonic() - self.started,
        }


def run_guard(fleet_name: str, robot: str, connect: list[str] | None, report: Path | None) -> None:
    """Load the fleet file and guard ``robot`` until SIGTERM/SIGINT (see :func:`agent.process.run_node`)."""
    run_guards(fleet_name, [Hosted(robot, connect, report)])


def run_guards(fleet_name: str, hosted: list[Hosted]) -> None:
    """:func:`run_guard` for each robot of ``hosted`` in this one process (:func:`agent.process.run_nodes`): the
    robots that connect to the same endpoints on one session where their link allows it
    (:func:`bridge.link.shares_session`), the others on a session each."""
    from agent.fleetfile import load_fleet
    from agent.process import NodeSpec, run_nodes
    from agent.zconfig import node_config

    fleet = load_fleet(fleet_name)

    def spec(h: Hosted) -> NodeSpec:
        fleet.robot(h.robot)

        def start(t: Transport) -> GuardNode:
            return GuardNode(fleet, h.robot, t)

        cfg = node_config(fleet.spec.zenoh, h.connect, source=fleet.source)
        share = h.endpoints if shares_session(fleet.robot(h.robot).backend) else None
        return NodeSpec(f"guard {h.robot}", cfg, start, h.report, share=share)

    run_nodes([spec(h) for h in hosted])


def register(app: typer.Typer) -> None:
    @app.command("guard")
    def guard(
        fleet: FleetOption,
        robot: Annotated[
            list[str],
            typer.Option(help="the robot this guard holds at zero when its bridge is gone; repeated, several"),
        ],
        connect: ConnectOption = None,
        robot_router: RobotRouterOption = None,
        report: ReportOption = None,
        report_dir: ReportDirOption = None,
    ) -> None:
        """Hold ROBOT at zero velocity while its bridge is gone (watches the bridge's liveliness token). With
        --robot repeated, one process guards several robots, on one Zenoh session per router where their link
        allows it."""
        run_guards(fleet, hosted_robots("guard", robot, connect, robot_router, report, report_dir))
