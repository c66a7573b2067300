"""The MCAP recorder over real Zenoh: every valid message in the bag, garbage counted and left out."""

from __future__ import annotations

from pathlib import Path

from agent import codec, keys
from agent.codec import Odometry2D, RelativePosition
from agent.fleetfile import build_fleet
from simfleet.world.recorder import Recorder, bag_counts
from tests.loopback import client, must_happen, router_session


def test_recorder_writes_a_readable_mcap_bag(tmp_path: Path) -> None:
    fleet = build_fleet(
        {
            "name": "sq",
            "formation": "square",
            "robots": [
                {"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0], "cmd_vel": "Twist" if i else "TwistStamped"}
                for i in range(4)
            ],
        },
        "test",
    )
    with router_session() as ep, client(ep, "rec") as tr, client(ep, "pub") as tp:
        rec = Recorder(tmp_path / "bag", fleet, tr)
        odom = tp.publisher(keys.odom("tb3_0"))
        cmd0 = tp.publisher(keys.cmd_vel("tb3_0"))
        cmd1 = tp.publisher(keys.cmd_vel("tb3_1"))
        rel = tp.publisher(keys.rel_out("sq", "tb3_2"))
        first = codec.encode_odometry(Odometry2D(0.0, 0.0, 0.0, 0.0, 0.0, 1))
        must_happen(lambda: all(p.matching() for p in (odom, cmd0, cmd1, rel)), what="every route: nothing is dropped")
        odom.put(first)
        for i in range(20):
            odom.put(codec.encode_odometry(Odometry2D(0.01 * i, 0.0, 0.0, 0.1, 0.0, i)))
            cmd0.put(codec.encode_cmd_vel("TwistStamped", 0.1, 0.0, i, "x"))
            cmd1.put(codec.encode_cmd_vel("Twist", 0.1, 0.0))
            rel.put(codec.encode(RelativePosition("tb3_2", "fleet", i + 1, i + 1, 0.0, 1.0)))
        rel.put(b"garbage")
        cmd1.put(codec.encode_cmd_vel("TwistStamped", 0.1, 0.0))  # the wrong type on tb3_1's key
        must_happen(lambda: sum(rec.received().values()) == sum(tp.published().values()), what="every sample recorded")
        rec.close()
    assert rec.malformed() == {"sq/tb3_2/rel/out": 1, "tb3_1/cmd_vel": 1}
    counts = bag_counts(tmp_path / "bag")
    assert counts == {
        "/tb3_0/odom": odom.count,
        "/tb3_0/cmd_vel": 20,
        "/tb3_1/cmd_vel": 20,
        "/sq/tb3_2/rel/out": 20,
    }
    assert (tmp_path / "bag" / "bag.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"
