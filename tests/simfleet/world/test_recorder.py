"""The MCAP recorder over real Zenoh: every valid message in the bag, garbage counted and left out."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from agent import codec, keys
from agent.codec import ControlPoint, Odometry2D, RelativePosition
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


def test_with_the_scene_the_bag_carries_transforms_markers_and_the_shape_error_that_mcap_ros2_decodes(
    tmp_path: Path,
) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from bridge.watch import TOPIC_MARKERS, TOPIC_SHAPE_ERROR, TOPIC_TF, base_frame

    fleet = build_fleet(
        {
            "name": "sq",
            "formation": "square",
            "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]} for i in range(4)],
        },
        "test",
    )
    names = fleet.robot_names
    with router_session() as ep, client(ep, "rec") as tr, client(ep, "pub") as tp:
        rec = Recorder(tmp_path / "bag", fleet, tr, scene=True)
        pubs = [tp.publisher(keys.pose("sq", r)) for r in names]
        must_happen(lambda: all(p.matching() for p in pubs), what="every route")
        seq = 0
        # every robot at its target, heading 0; rounds until the scene has been written with every robot placed
        while rec.scene_written().get(TOPIC_SHAPE_ERROR, 0) < 2 and seq < 1000:
            seq += 1
            for i, (r, p) in enumerate(zip(names, pubs, strict=True)):
                x, y = fleet.formation.targets[i]
                p.put(codec.encode(ControlPoint(r, "fleet", seq, seq, float(x), float(y), 0.0)))
            must_happen(lambda s=seq: sum(rec.received().values()) == s * len(names), what="the round recorded")
        rec.close()
    written = rec.scene_written()
    assert written[TOPIC_TF] == written[TOPIC_MARKERS] >= written[TOPIC_SHAPE_ERROR] >= 2
    assert bag_counts(tmp_path / "bag") == {f"/sq/{r}/pose": seq for r in names}  # the fleet's own, as before
    assert bag_counts(tmp_path / "bag", scene=True) == {**{f"/sq/{r}/pose": seq for r in names}, **written}

    last: dict[str, object] = {}
    with (tmp_path / "bag" / "bag.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages(
            topics=[TOPIC_TF, TOPIC_MARKERS, TOPIC_SHAPE_ERROR]
        ):
            last[channel.topic] = decoded
    tf: Any = last[TOPIC_TF]
    assert {t.child_frame_id for t in tf.transforms} == {base_frame(r) for r in names}
    assert all(t.header.frame_id == "fleet" for t in tf.transforms)
    markers: Any = last[TOPIC_MARKERS]
    by_ns: dict[str, list[Any]] = {}
    for mk in markers.markers:
        by_ns.setdefault(mk.ns, []).append(mk)
    assert len(by_ns["robots"]) == len(by_ns["labels"]) == len(names)
    assert {mk.text.split(":")[0] for mk in by_ns["labels"]} == set(names)
    n_edges = len(fleet.formation.edges)
    assert len(by_ns["edges"][0].points) == len(by_ns["targets"][0].points) == 2 * n_edges
    err: Any = last[TOPIC_SHAPE_ERROR]
    assert err.data == pytest.approx(0.0, abs=1e-9)
