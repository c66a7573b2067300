"""The codec's hot messages: one-struct layouts (``agent.cdr``) against rosbags, the same messages in the same run.

For the fleet's flat messages the rosbags side is the codec's own slower path (``codec._encode_slow`` /
``codec._decode_slow``: rosbags plus the same validation, what every message went through before the layouts);
for nav_msgs/Odometry and TwistStamped, rosbags' ``serialize_cdr`` of a message object built once and
``deserialize_cdr`` alone (no validation): a floor under what those paths cost before. Prints microseconds per
message and the ratios; ``--out`` writes them as JSON.

    .venv/bin/python bench/bench_codec.py --out docs/runtime/bench-codec.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import timeit
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent import codec
from agent.codec import ControlPoint, ControlVelocity, Odometry2D, RelativePosition

STAMP_NS = 1_700_000_000_123_456_789


def per_call_us(fn: Callable[[], Any], number: int, repeat: int) -> float:
    """The best of ``repeat`` runs of ``number`` calls, in microseconds per call (the least disturbed run)."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


Case = tuple[str, Callable[[], Any], Callable[[], Any], Callable[[], Any], Callable[[], Any]]


def cases() -> list[Case]:
    """(name, encode, decode, rosbags encode, rosbags decode) per message."""
    out: list[Case] = []
    for msg in (
        RelativePosition("tb3_1", "world", STAMP_NS, 7, 0.5, -1.25, 0.01, 0.02, 3),
        ControlPoint("tb3_1", "world", STAMP_NS, 7, 0.5, -1.25, 0.3),
        ControlVelocity("tb3_1", "world", STAMP_NS, 8, 7, 1, 0.1, -0.2),
    ):
        cls: type[Any] = type(msg)
        raw = codec.encode(msg)
        out.append(
            (
                cls.__name__,
                partial(codec.encode, msg),
                partial(codec.decode, raw, cls),
                partial(codec._encode_slow, msg),
                partial(codec._decode_slow, raw, cls),
            )
        )
    ts = codec.typestore()
    odom = Odometry2D(1.0, 2.0, 0.3, 0.1, 0.2, STAMP_NS, "tb3_0/odom", "tb3_0/base_footprint")
    raw_odom = codec.encode_odometry(odom)
    odom_msg = codec.deserialize(raw_odom, codec.ODOMETRY)
    out.append(
        (
            "Odometry",
            lambda: codec.encode_odometry(odom),
            lambda: codec.decode_odometry(raw_odom),
            lambda: bytes(ts.serialize_cdr(odom_msg, codec.ODOMETRY)),
            lambda: ts.deserialize_cdr(raw_odom, codec.ODOMETRY),
        )
    )
    raw_tw = codec.encode_cmd_vel("TwistStamped", 0.1, 0.2, STAMP_NS, "tb3_0/base_footprint")
    tw_msg = codec.deserialize(raw_tw, codec.TWIST_STAMPED)
    out.append(
        (
            "TwistStamped",
            lambda: codec.encode_cmd_vel("TwistStamped", 0.1, 0.2, STAMP_NS, "tb3_0/base_footprint"),
            lambda: codec.decode_cmd_vel(raw_tw, "TwistStamped"),
            lambda: bytes(ts.serialize_cdr(tw_msg, codec.TWIST_STAMPED)),
            lambda: ts.deserialize_cdr(raw_tw, codec.TWIST_STAMPED),
        )
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--number", type=int, default=20_000, help="calls per timing")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    rows = []
    print(f"{'message':<16}{'encode us':>11}{'rosbags':>9}{'x':>6}{'decode us':>11}{'rosbags':>9}{'x':>6}")
    for name, enc, dec, enc_ref, dec_ref in cases():
        e, d = per_call_us(enc, a.number, a.repeat), per_call_us(dec, a.number, a.repeat)
        e_ref, d_ref = per_call_us(enc_ref, a.number, a.repeat), per_call_us(dec_ref, a.number, a.repeat)
        rows.append(
            {
                "message": name,
                "encode_us": round(e, 2),
                "rosbags_encode_us": round(e_ref, 2),
                "encode_x": round(e_ref / e, 2),
                "decode_us": round(d, 2),
                "rosbags_decode_us": round(d_ref, 2),
                "decode_x": round(d_ref / d, 2),
            }
        )
        print(f"{name:<16}{e:>11.2f}{e_ref:>9.2f}{e_ref / e:>6.1f}{d:>11.2f}{d_ref:>9.2f}{d_ref / d:>6.1f}")
    report = {"load_average_1min": os.getloadavg()[0], "number": a.number, "repeat": a.repeat, "rows": rows}
    if a.out:
        a.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
