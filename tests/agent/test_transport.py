"""The transport over a real Zenoh router on loopback: publish, subscribe, counts, liveliness."""

from __future__ import annotations

import threading
from collections.abc import Callable

import pytest

from agent.transport import Received
from tests.loopback import client, must_happen, router_session


def test_publish_subscribe_and_counts_through_a_router() -> None:
    with router_session() as ep, client(ep, "a") as a, client(ep, "b") as b:
        got: list[Received] = []
        b.subscribe("f/*/x", got.append)
        pub = a.publisher("f/r1/x")
        must_happen(pub.matching, what="the route to b")  # from now on nothing put is dropped for want of one
        for i in range(50):
            pub.put(bytes([i]))
        must_happen(lambda: len(got) == 50, what="50 samples at b")
        assert [r.payload for r in got] == [bytes([i]) for i in range(50)]
        assert all(r.key == "f/r1/x" for r in got)
        assert a.published() == {"f/r1/x": 50}
        assert b.received() == {"f/*/x": 50}


def test_liveliness_token_appears_and_goes_with_its_session() -> None:
    with router_session() as ep, client(ep, "watcher") as w:
        seen: dict[str, bool] = {}
        w.watch_liveliness("f/*/alive/*", lambda k, alive: seen.__setitem__(k, alive))
        with client(ep, "agent") as a:
            a.token("f/tb3_0/alive/agent")
            must_happen(lambda: seen.get("f/tb3_0/alive/agent") is True, what="the token")
        must_happen(lambda: seen.get("f/tb3_0/alive/agent") is False, what="the token gone")


def test_a_failing_callback_is_counted_not_fatal() -> None:
    with router_session() as ep, client(ep, "a") as a, client(ep, "b") as b:
        ok: list[bytes] = []

        def cb(r: Received) -> None:
            if r.payload == b"bad":
                raise ValueError("boom")
            ok.append(r.payload)

        b.subscribe("k", cb)
        pub = a.publisher("k")
        must_happen(pub.matching, what="the route to b")
        pub.put(b"bad")
        pub.put(b"good")
        must_happen(lambda: ok == [b"good"], what="the sample after the failing one")
        assert b.callback_errors == 1


def test_shares_of_one_session_count_their_own_and_leave_it_open_for_the_others() -> None:
    got: dict[str, list[str]] = {"a": [], "b": []}
    with router_session() as ep, client(ep, "process") as shared, client(ep, "other") as other:
        a, b = shared.share("a"), shared.share("b")
        sub_a = a.subscribe("t/x", lambda rx: got["a"].append(rx.key))
        b.subscribe("t/*", lambda rx: got["b"].append(rx.key), direct=True)
        a.token("t/alive/a")
        b.token("t/alive/b")
        alive: dict[str, bool] = {}
        other.watch_liveliness("t/alive/*", lambda key, up: alive.__setitem__(key, up))
        pub = other.publisher("t/x")
        must_happen(lambda: pub.matching() and len(alive) == 2, what="both shares' subscriptions and tokens")
        a.publisher("t/y").put(b"from a")  # a share's put reaches the other share of the same session
        pub.put(b"1")
        must_happen(lambda: got["a"] == ["t/x"] and sorted(got["b"]) == ["t/x", "t/y"], what="each its samples")
        assert a.published() == {"t/y": 1} and b.published() == {}
        assert a.received() == {"t/x": 1} and b.received() == {"t/*": 2}
        a.unsubscribe(sub_a)
        a.close()  # undeclares a's token and subscription only
        must_happen(lambda: alive == {"t/alive/a": False, "t/alive/b": True}, what="a's token gone, b's kept")
        pub.put(b"2")
        must_happen(lambda: got["b"].count("t/x") == 2, what="b still hearing")
        assert got["a"] == ["t/x"]
        assert a.zid == b.zid == shared.zid != other.zid != ""  # one session, by its Zenoh id
    assert shared.zid == a.zid  # kept after closing, for the reports written then


def test_a_newest_only_subscription_hands_a_slow_callback_the_latest_sample_not_a_backlog() -> None:
    import threading

    got: list[bytes] = []
    release = threading.Event()

    def slow(rx: Received) -> None:
        got.append(rx.payload)
        release.wait(10)  # holds the first sample's turn until every other one has been put

    with router_session() as ep, client(ep, "slow") as a, client(ep, "fast") as b:
        sub = a.subscribe("t/state", slow, newest=True)
        pub = b.publisher("t/state")
        must_happen(pub.matching, what="the subscription at the router")
        pub.put(b"0")
        must_happen(lambda: got == [b"0"], what="the first sample in the callback")
        for k in range(1, 201):
            pub.put(str(k).encode())
        fence = b.publisher("t/fence")
        seen: list[str] = []
        a.subscribe("t/fence", lambda rx: seen.append(rx.key))
        must_happen(fence.matching, what="the fence's subscription")
        fence.put(b"after")  # the same route: once it is in, every state put before it is too
        must_happen(lambda: seen == ["t/fence"], what="the fence")
        release.set()
        must_happen(lambda: got[-1] == b"200", what="the newest sample")
        assert got == [b"0", b"200"]  # the 199 between them superseded while the callback was busy
        a.unsubscribe(sub)


def test_a_handoff_subscription_takes_its_sessions_own_samples_in_the_putting_thread_once_and_others_by_zenoh() -> None:
    got: list[tuple[bytes, int]] = []
    with router_session() as ep, client(ep, "process") as shared, client(ep, "other") as other:
        agent, bridge = shared.share("agent"), shared.share("bridge")
        sub = agent.subscribe("f/r/pose", lambda rx: got.append((rx.payload, threading.get_ident())), handoff=True)
        marks: list[bytes] = []
        agent.subscribe("f/mark", lambda rx: marks.append(rx.payload))
        remote, mark = other.publisher("f/r/pose"), other.publisher("f/mark")
        must_happen(lambda: remote.matching() and mark.matching(), what="the subscriptions' routes")
        pose = bridge.publisher("f/r/pose")
        pose.put(b"local")
        assert got == [(b"local", threading.get_ident())]  # handed over before put returned, in this thread
        remote.put(b"remote")
        mark.put(b"after both")  # sent after the remote sample on the same route: heard after it
        must_happen(lambda: marks == [b"after both"] and len(got) == 2, what="the remote sample and the mark")
        assert got[1][0] == b"remote" and got[1][1] != threading.get_ident()  # from Zenoh, on its thread
        pose.put(b"local 2")
        mark.put(b"again")
        must_happen(lambda: len(marks) == 2, what="the second mark")
        assert [g[0] for g in got] == [b"local", b"remote", b"local 2"]  # no local sample came twice
        assert agent.received()["f/r/pose"] == 3 and bridge.published() == {"f/r/pose": 2}
        agent.unsubscribe(sub)
        pose.put(b"after")  # handed to nobody now
        assert len(got) == 3
        with pytest.raises(ValueError, match="one exact key"):
            agent.subscribe("f/*/pose", got.append, handoff=True)


def test_shares_subscribing_one_key_expression_get_its_samples_from_one_zenoh_subscription() -> None:
    got: dict[str, list[tuple[bytes, int]]] = {"a": [], "b": [], "c": []}

    def into(name: str, fail_first: bool = False) -> Callable[[Received], None]:
        def cb(rx: Received) -> None:
            if fail_first and not got[name]:
                got[name].append((b"failed", 0))
                raise ValueError("boom")
            got[name].append((rx.payload, threading.get_ident()))

        return cb

    with router_session() as ep, client(ep, "process") as shared, client(ep, "other") as other:
        a, b, c = shared.share("a"), shared.share("b"), shared.share("c")
        sub_a = a.subscribe("t/cell", into("a", fail_first=True))
        b.subscribe("t/cell", into("b"))
        c.subscribe("t/*", into("c"))
        assert shared.fanout() == {"t/cell": 2, "t/*": 1}
        pub = other.publisher("t/cell")
        must_happen(pub.matching, what="the route to the process")
        pub.put(b"1")
        must_happen(lambda: len(got["b"]) == 1 and len(got["c"]) == 1, what="the sample at b and c")
        assert got["a"] == [(b"failed", 0)] and a.callback_errors == 1 and b.callback_errors == 0
        pub.put(b"2")
        must_happen(lambda: len(got["a"]) == 2 and len(got["b"]) == 2, what="the second sample at a and b")
        assert got["a"][1][1] == got["b"][1][1]  # one delivery into Python, on one thread, handed to both in turn
        assert a.received() == {"t/cell": 2} and b.received() == {"t/cell": 2} and c.received() == {"t/*": 2}
        a.unsubscribe(sub_a)
        assert shared.fanout() == {"t/cell": 1, "t/*": 1}
        pub.put(b"3")
        must_happen(lambda: len(got["b"]) == 3 and len(got["c"]) == 3, what="the third sample at b and c")
        assert len(got["a"]) == 2
        b.close()  # the last subscriber of t/cell: its Zenoh subscription goes
        assert shared.fanout() == {"t/*": 1}
        only = other.publisher("t/only/x")
        sub_only = a.subscribe("t/only/*", into("a"))
        must_happen(only.matching, what="the route of a key expression subscribed once")
        a.unsubscribe(sub_only)
        must_happen(lambda: not only.matching(), what="the route gone with its last subscriber")
        d = shared.share("d")
        d.subscribe("t/cell", lambda rx: got["b"].append((rx.payload, -1)))
        must_happen(pub.matching, what="t/cell subscribed again")
        pub.put(b"4")
        must_happen(lambda: got["b"][-1] == (b"4", -1), what="the sample at the new subscriber")
        assert len(got["a"]) == 2
