"""The floor under the runtime's `transport` stage: a Zenoh round trip between two Python processes via a router.

Three processes on loopback: a router, an echo (subscribes to ``ping``, puts each payload back on ``pong``, both
express) and this one, which puts ``ping`` and waits for its ``pong``, ``--count`` times, either back to back or
every ``--period`` s (the runtime's 20 Hz: the processes sleep between messages and must be woken). Prints the
round trip's p50 and p99 (two one-way trips, each put -> router -> subscriber callback).

    .venv/bin/python bench/zenoh_pingpong.py --count 500
    .venv/bin/python bench/zenoh_pingpong.py --count 200 --period 0.05
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import threading
import time

ROLE_CODE = {
    "router": "import time, zenoh, json, sys; s = zenoh.open(zenoh.Config.from_json5(sys.argv[1])); time.sleep(3600)",
    "echo": (
        "import time, zenoh, json, sys; s = zenoh.open(zenoh.Config.from_json5(sys.argv[1]));"
        "p = s.declare_publisher('pong', express=True);"
        "u = s.declare_subscriber('ping', lambda x: p.put(x.payload.to_bytes())); time.sleep(3600)"
    ),
}


def config(mode: str, endpoint: str) -> str:
    side = "listen" if mode == "router" else "connect"
    return json.dumps({"mode": mode, side: {"endpoints": [endpoint]}, "scouting": {"multicast": {"enabled": False}}})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=500)
    ap.add_argument("--period", type=float, default=0.0, help="seconds between pings (0: back to back)")
    a = ap.parse_args()
    import zenoh

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    procs = [subprocess.Popen([sys.executable, "-c", ROLE_CODE["router"], config("router", endpoint)])]
    try:
        time.sleep(1.0)  # a benchmark's set-up, not a test: the router needs a moment to listen
        procs.append(subprocess.Popen([sys.executable, "-c", ROLE_CODE["echo"], config("client", endpoint)]))
        with zenoh.open(zenoh.Config.from_json5(config("client", endpoint))) as session:
            got = threading.Event()
            rtts: list[float] = []

            def on(sample: zenoh.Sample) -> None:
                rtts.append(time.perf_counter() - float(sample.payload.to_bytes().decode()))
                got.set()

            pub = session.declare_publisher("ping", express=True)
            session.declare_subscriber("pong", on)
            while not rtts:  # until the echo answers
                pub.put(repr(time.perf_counter()).encode())
                got.wait(0.2)
            rtts.clear()
            for _ in range(a.count):
                got.clear()
                pub.put(repr(time.perf_counter()).encode())
                got.wait(1.0)
                time.sleep(a.period or 0.001)
        rtts.sort()
        p50, p99 = rtts[len(rtts) // 2], rtts[int(len(rtts) * 0.99)]
        print(f"round trip via the router, {len(rtts)} pings every {a.period or 0.001:g} s: "
              f"p50 {1e3 * p50:.3f} ms, p99 {1e3 * p99:.3f} ms")  # fmt: skip
    finally:
        for p in procs:
            p.kill()
            p.wait()


if __name__ == "__main__":
    main()
