"""The network emulator: seeded fates with the configured statistics, and relaying only to neighbours."""

from __future__ import annotations

import numpy as np

from agent import codec, keys
from agent.codec import RelativePosition
from agent.fleetfile import LinkFault, build_fleet
from agent.transport import Received
from simfleet.world.network import REORDER_HOLD_S, NetworkEmulator, decide
from tests.loopback import client, must_happen, router_session


def fates(fault: LinkFault, seed: int, n: int = 4000) -> list[tuple[bool, tuple[float, ...], bool]]:
    rng = np.random.default_rng([seed, 0, 1])
    return [(f.dropped, f.delays, f.reordered) for f in (decide(fault, rng) for _ in range(n))]


def test_fates_are_reproducible_and_have_the_configured_statistics() -> None:
    fault = LinkFault(loss=0.2, latency_s=0.05, jitter_s=0.01, duplicate=0.1, reorder=0.05)
    a, b = fates(fault, 7), fates(fault, 7)
    assert a == b
    assert a != fates(fault, 8)
    dropped = np.array([d for d, _, _ in a])
    assert abs(dropped.mean() - 0.2) < 0.03
    kept = [(delays, reo) for d, delays, reo in a if not d]
    dup = np.array([len(delays) == 2 for delays, _ in kept])
    assert abs(dup.mean() - 0.1) < 0.02
    base = np.array([delays[0] - (REORDER_HOLD_S if reo else 0.0) for delays, reo in kept])
    assert base.min() >= 0.04 - 1e-12 and base.max() <= 0.06 + 1e-12
    np.testing.assert_allclose(base.mean(), 0.05, atol=1e-3)
    assert abs(np.mean([reo for _, reo in kept]) - 0.05) < 0.015


def test_no_faults_means_immediate_delivery() -> None:
    f = fates(LinkFault(), 1, 100)
    assert all(not d and delays == (0.0,) and not reo for d, delays, reo in f)


def test_the_emulator_relays_to_neighbours_only_and_counts() -> None:
    fleet = build_fleet(
        {
            "name": "sq",
            "formation": "square",
            "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]} for i in range(4)],
            "network": {"seed": 3, "links": [{"from": "tb3_1", "to": "tb3_0", "loss": 1.0}]},
        },
        "test",
    )
    with router_session() as ep, client(ep, "emu") as te, client(ep, "agents") as ta:
        emu = NetworkEmulator(fleet, te)
        got: list[Received] = []
        ta.subscribe("sq/*/rel/in/*", got.append)
        pub = ta.publisher(keys.rel_out("sq", "tb3_1"))
        raw = codec.encode(RelativePosition("tb3_1", "fleet", 1, 1, 0.0, 0.0))
        # both hops routed: nothing is lost but by the faults
        must_happen(lambda: pub.matching() and emu.routed(), what="both hops routed")
        for _ in range(10):
            pub.put(raw)
        must_happen(
            lambda: emu.totals().offered == 20 and len(got) == emu.totals().passed == 10, what="20 offered, 10 passed"
        )
        assert {r.key for r in got} == {"sq/tb3_2/rel/in/tb3_1"}  # tb3_1's neighbours: tb3_0 (all lost), tb3_2
        t = emu.totals()
        assert t.dropped == t.passed == t.offered // 2 and t.offered % 2 == 0
        links = emu.per_link()
        assert links["tb3_1->tb3_0"]["passed"] == 0 and links["tb3_1->tb3_0"]["dropped"] == t.dropped
        assert links["tb3_1->tb3_2"]["dropped"] == 0 and links["tb3_1->tb3_2"]["passed"] == t.passed
        assert all(c["offered"] == 0 for name, c in links.items() if not name.startswith("tb3_1->"))
        emu.flush()


def test_the_emulator_relays_robots_that_are_not_neighbours_while_they_are_in_range() -> None:
    fleet = build_fleet(
        {
            "name": "sq",
            "formation": "square",
            "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]} for i in range(4)],
            "network": {"seed": 3, "links": [{"from": "tb3_3", "to": "tb3_1", "loss": 1.0}]},
        },
        "test",
    )
    with router_session() as ep, client(ep, "emu") as te, client(ep, "agents") as ta:
        emu = NetworkEmulator(fleet, te)
        assert 2.0 < emu.relay_range_m < 3.0  # the sensing range, and 0.5 s of two Burgers' fastest motion
        got: list[Received] = []
        ta.subscribe("sq/*/rel/in/*", got.append)  # tb3_1 and tb3_3 are not neighbours (0-1, 1-2, 2-3, 0-3, 0-2)
        pub1, pub3 = ta.publisher(keys.rel_out("sq", "tb3_1")), ta.publisher(keys.rel_out("sq", "tb3_3"))
        must_happen(lambda: pub1.matching() and pub3.matching() and emu.routed(), what="every hop routed")

        def send(pub: object, sender: str, seq: int, x: float) -> None:
            pub.put(codec.encode(RelativePosition(sender, "fleet", seq, seq, x, 0.0)))  # type: ignore[attr-defined]

        send(pub3, "tb3_3", 1, 3.0)
        send(pub1, "tb3_1", 1, 1.0)  # 2 m from tb3_3: relayed to it
        must_happen(lambda: any(r.key == "sq/tb3_3/rel/in/tb3_1" for r in got), what="tb3_1 relayed to tb3_3")
        send(pub3, "tb3_3", 2, 4.0)
        send(pub1, "tb3_1", 2, 1.0)  # now 3 m away: not relayed, and not offered
        send(pub1, "tb3_1", 3, 2.0)  # 2 m again

        def relayed_to_3() -> list[int]:
            return [codec.decode(r.payload, RelativePosition).seq for r in got if r.key == "sq/tb3_3/rel/in/tb3_1"]

        # passed by the emulator, then heard: the relayed message is still on its way when the count moves
        must_happen(lambda: emu.per_link()["tb3_1->tb3_3"]["passed"] == 2 and len(relayed_to_3()) == 2,
                    what="the second message in range, relayed and heard")  # fmt: skip
        links = emu.per_link()
        assert links["tb3_1->tb3_3"] == {**links["tb3_1->tb3_3"], "offered": 2, "dropped": 0}
        assert relayed_to_3() == [1, 3]
        send(pub3, "tb3_3", 3, 3.0)  # in range of tb3_1 again, on a link that loses everything
        must_happen(lambda: emu.per_link()["tb3_3->tb3_1"]["dropped"] == 1, what="tb3_3's message lost")
        assert emu.per_link()["tb3_3->tb3_1"]["passed"] == 0
        emu.flush()


def test_without_the_filter_the_emulator_makes_links_between_neighbours_only() -> None:
    fleet = build_fleet(
        {
            "name": "sq",
            "formation": "square",
            "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]} for i in range(4)],
            "safety": {"enabled": False},
        },
        "test",
    )
    with router_session() as ep, client(ep, "emu") as te:
        emu = NetworkEmulator(fleet, te)
        edges = fleet.formation.edges.tolist()
        assert sorted(emu.per_link()) == sorted(f"tb3_{a}->tb3_{b}" for x, y in edges for a, b in ((x, y), (y, x)))
        emu.flush()
