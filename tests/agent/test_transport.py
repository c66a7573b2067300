"""The transport over a real Zenoh router on loopback: publish, subscribe, counts, liveliness."""

from __future__ import annotations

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
