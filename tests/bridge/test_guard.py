"""The guard: when it holds a robot (pure logic, clock passed in), and a guard on real Zenoh holding a robot
at zero while its bridge's liveliness token is gone, then letting go when it returns."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from typing import Any

from agent import codec, keys
from agent.fleetfile import build_fleet, load_fleet
from agent.transport import Received, Transport
from bridge.guard import RECHECK_CONFIRM, GuardCore, GuardNode
from tests.loopback import client, must_happen, router_session

NS = 1_000_000_000


class Clock:
    def __init__(self) -> None:
        self.t = 0

    def __call__(self) -> int:
        return self.t


def test_a_guard_that_never_saw_its_bridge_holds_after_the_startup_time() -> None:
    clock = Clock()
    core = GuardCore(0.5, clock)
    assert not core.holding()
    clock.t = int(0.49 * NS)
    assert not core.holding()
    clock.t = int(0.5 * NS)
    assert core.holding()
    core.on_bridge(True)
    assert not core.holding() and core.counters.bridge_appeared == 1


def test_the_bridge_vanishing_holds_at_once_and_its_return_lets_go() -> None:
    clock = Clock()
    core = GuardCore(0.5, clock)
    core.on_bridge(True)
    core.on_bridge(False)
    assert core.holding()  # no startup wait once the bridge was seen
    core.on_bridge(False)  # a repeated delete counts once
    assert core.counters.bridge_lost == 1
    core.on_bridge(True)
    assert not core.holding() and core.counters.bridge_lost == 1
    assert core.counters.bridge_appeared == 2


def test_a_recheck_corrects_the_subscription_only_when_it_disagreed_twice_with_the_subscription_silent() -> None:
    core = GuardCore(0.5, Clock())
    core.on_bridge(True)
    started = core.recheck_started()
    assert not core.on_recheck(True, started) and not core.holding()  # agreeing: nothing changes
    started = core.recheck_started()
    assert not core.on_recheck(False, started) and not core.holding()  # one answer may race the token: a doubt
    assert core.counters.recheck_doubts == 1 and core.counters.recheck_corrections == 0
    started = core.recheck_started()
    assert not core.on_recheck(True, started)  # an agreeing answer ends the streak
    for _ in range(RECHECK_CONFIRM - 1):
        assert not core.on_recheck(False, core.recheck_started()) and not core.holding()
    assert core.on_recheck(False, core.recheck_started()) and core.holding()  # the token is gone, whatever it said
    assert core.counters.bridge_lost == 1 and core.counters.recheck_corrections == 1
    core.on_bridge(True)
    for _ in range(RECHECK_CONFIRM - 1):
        assert not core.on_recheck(False, core.recheck_started())
    started = core.recheck_started()
    core.on_bridge(True)  # news from the subscription while the query was out is newer than its answer
    assert not core.on_recheck(False, started) and not core.holding()
    for _ in range(RECHECK_CONFIRM - 1):  # and the streak starts again after it
        assert not core.on_recheck(False, core.recheck_started()) and not core.holding()
    assert core.counters.recheck_corrections == 1
    core.on_unanswered()  # a query that timed out: counted, not taken for absence
    assert not core.holding() and core.counters.recheck_unanswered == 1


def test_a_liveliness_query_tells_a_missing_token_from_no_answer() -> None:
    """A router finishes a query for a token it does not hold at once (absent: ``False``, well before the timeout),
    so a query that runs to its timeout is no answer (``None``), not absence: a loaded CI machine once turned such
    a silence into a false "bridge gone"."""
    with router_session() as ep, client(ep, "asker") as asker, client(ep, "holder") as holder:
        assert asker.liveliness_present("fleet/tb3_0/alive/bridge", 2.0) is False
        holder.token("fleet/tb3_0/alive/bridge")
        must_happen(lambda: asker.liveliness_present("fleet/tb3_0/alive/bridge", 2.0) is True)


def fleet_on(endpoint: str) -> Any:
    data = load_fleet("exp1-square-line").spec.model_dump(mode="json", by_alias=True)
    data["zenoh"]["router"] = [endpoint]
    data["formation"] = load_fleet("exp1-square-line").formation.to_spec()
    return build_fleet(data, "guard test")


class GuardRig:
    """A guard of ``tb3_0`` running on real Zenoh beside a bridge's session holding its token; ``got``: every
    cmd_vel the robot's side heard."""

    def __init__(self, endpoint: str, fleet: Any, guard: GuardNode) -> None:
        self.endpoint, self.fleet, self.guard = endpoint, fleet, guard
        self.got: list[Received] = []
        self.bridge = self.start_bridge("bridge")

    def start_bridge(self, name: str) -> Transport:
        """A bridge's session declaring the bridge token (its close is the bridge dying)."""
        self.bridge = client(self.endpoint, name).__enter__()
        self.bridge.token(keys.bridge_alive(self.fleet.name, "tb3_0"))
        return self.bridge


@contextlib.contextmanager
def running_guard() -> Iterator[GuardRig]:
    """:class:`GuardRig` with the guard's loop on a thread of its own, stopped and closed on the way out."""
    with router_session() as ep, client(ep, "robot") as robot, client(ep, "guard") as tg:
        fleet = fleet_on(ep)
        rig = GuardRig(ep, fleet, GuardNode(fleet, "tb3_0", tg))
        robot.subscribe(keys.cmd_vel("tb3_0"), rig.got.append)
        stop = threading.Event()
        loop = threading.Thread(target=rig.guard.run, args=(stop,), daemon=True)
        loop.start()
        try:
            yield rig
        finally:
            stop.set()
            loop.join(5.0)
            rig.bridge.close()
            rig.guard.close()
        assert not loop.is_alive()


def test_a_guard_on_zenoh_sends_zero_only_while_the_bridge_token_is_gone() -> None:
    with running_guard() as rig:
        guard, got = rig.guard, rig.got
        must_happen(lambda: guard.core.bridge_present)
        must_happen(lambda: guard.loop.stats.ticks > 20)  # over a second of ticks with the bridge there
        assert got == [] and guard.link is None
        rig.bridge.close()  # its token goes, as when the process dies
        must_happen(lambda: len(got) >= 3)
        for rx in got:
            c = codec.decode_cmd_vel(rx.payload, "TwistStamped")
            assert (c.linear_x, c.angular_z, c.frame_id) == (0.0, 0.0, "tb3_0/base_footprint")
        rig.start_bridge("bridge again")
        must_happen(lambda: guard.link is None and guard.core.bridge_present)
        n = len(got)
        ticks = guard.loop.stats.ticks
        must_happen(lambda: guard.loop.stats.ticks > ticks + 10)
        assert len(got) == n  # nothing more once the bridge is back
        c = vars(guard.core.counters).copy()
    assert {k: c[k] for k in ("bridge_appeared", "bridge_lost", "holds", "link_opens", "link_errors")} == {
        "bridge_appeared": 2, "bridge_lost": 1, "holds": 1, "link_opens": 1, "link_errors": 0
    }  # fmt: skip
    rep = guard.report()
    assert rep["published"] == {keys.cmd_vel("tb3_0"): c["zero_sent"]} and rep["link"]["cmd_sent"] == c["zero_sent"]
    assert c["zero_sent"] == len(got)


def test_a_guard_told_of_a_token_that_is_gone_holds_the_robot_after_its_confirming_rechecks() -> None:
    with running_guard() as rig:
        guard, got = rig.guard, rig.got
        must_happen(lambda: guard.core.bridge_present)
        must_happen(lambda: guard.core.counters.rechecks >= 1)
        assert guard.core.counters.recheck_corrections == 0 and got == []  # the query agrees with the token
        rig.bridge.close()
        must_happen(lambda: len(got) >= 1)
        guard.core.on_bridge(True)  # a late word that the token is there, as a racing history answer gives
        assert not guard.core.holding()
        must_happen(lambda: guard.core.counters.recheck_corrections == 1 and guard.core.holding())
        n = len(got)
        must_happen(lambda: len(got) >= n + 3)  # zeros again, from the recheck's word
