"""The transport over a real Zenoh router on loopback: publish, subscribe, counts, liveliness."""

from __future__ import annotations

from agent.transport import Received
from tests.loopback import client, put_until, router_session, wait_for


def test_publish_subscribe_and_counts_through_a_router() -> None:
    with router_session() as ep, client(ep, "a") as a, client(ep, "b") as b:
        got: list[Received] = []
        b.subscribe("f/*/x", got.append)
        pub = a.publisher("f/r1/x")
        assert wait_for(pub.matching)  # the route exists: from now on nothing put is dropped for want of one
        for i in range(50):
            pub.put(bytes([i]))
        assert wait_for(lambda: len(got) == 50)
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
            assert wait_for(lambda: seen.get("f/tb3_0/alive/agent") is True)
        assert wait_for(lambda: seen.get("f/tb3_0/alive/agent") is False)


def test_a_failing_callback_is_counted_not_fatal() -> None:
    with router_session() as ep, client(ep, "a") as a, client(ep, "b") as b:
        ok: list[bytes] = []

        def cb(r: Received) -> None:
            if r.payload == b"bad":
                raise ValueError("boom")
            ok.append(r.payload)

        b.subscribe("k", cb)
        pub = a.publisher("k")
        assert put_until(lambda: pub.put(b"bad"), lambda: b.callback_errors > 0)
        pub.put(b"good")
        assert wait_for(lambda: ok == [b"good"])
