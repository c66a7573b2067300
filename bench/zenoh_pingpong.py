"""The floor under the runtime's `transport` stage: a Zenoh round trip between two Python processes via a router.

Three processes on loopback: a router, an echo (subscribes to ``ping``, puts each payload back on ``pong``, both
express) and this one, which puts ``ping`` and waits for its ``pong``, ``--count`` times, either back to back or
every ``--period`` s (the runtime's 20 Hz: the processes sleep between messages and must be woken). Prints the
round trip's p50 and p99 (two one-way trips, each put -> router -> subscriber callback). With ``--direct`` the
echo and this process are peers: the echo also listens on a port of its own and this process connects to it as
well as to the router, so the samples go straight from one to the other (what a direct link between an agent and
its bridge would give); both ways are measured in the same run, one after the other.

    .venv/bin/python bench/zenoh_pingpong.py --count 500
    .venv/bin/python bench/zenoh_pingpong.py --count 200 --period 0.05 --direct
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


def config(mode: str, endpoint: str, listen: str | None = None, also: str | None = None) -> str:
    side = "listen" if mode == "router" else "connect"
    cfg: dict[str, object] = {"mode": mode, side: {"endpoints": [endpoint, *([also] if also else [])]},
                              "scouting": {"multicast": {"enabled": False}}}  # fmt: skip
    if listen:
        cfg["listen"] = {"endpoints": [listen]}
    return json.dumps(cfg)


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def round_trips(router: str, count: int, period: float, direct: bool) -> list[float]:
    """``count`` round trips through a fresh echo process, via the router or (``direct``) peer to peer."""
    import zenoh

    own = free_endpoint() if direct else None
    mode = "peer" if direct else "client"
    echo = subprocess.Popen([sys.executable, "-c", ROLE_CODE["echo"], config(mode, router, listen=own)])
    try:
        with zenoh.open(zenoh.Config.from_json5(config(mode, router, also=own))) as session:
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
            for _ in range(count):
                got.clear()
                pub.put(repr(time.perf_counter()).encode())
                got.wait(1.0)
                time.sleep(period or 0.001)
        return sorted(rtts)
    finally:
        echo.kill()
        echo.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=500)
    ap.add_argument("--period", type=float, default=0.0, help="seconds between pings (0: back to back)")
    ap.add_argument("--direct", action="store_true", help="also peer to peer, the same run")
    a = ap.parse_args()
    endpoint = free_endpoint()
    router = subprocess.Popen([sys.executable, "-c", ROLE_CODE["router"], config("router", endpoint)])
    try:
        time.sleep(1.0)  # a benchmark's set-up, not a test: the router needs a moment to listen
        for direct in (False, True) if a.direct else (False,):
            rtts = round_trips(endpoint, a.count, a.period, direct)
            p50, p99 = rtts[len(rtts) // 2], rtts[int(len(rtts) * 0.99)]
            print(f"round trip {'peer to peer' if direct else 'via the router'}, {len(rtts)} pings every "
                  f"{a.period or 0.001:g} s: p50 {1e3 * p50:.3f} ms, p99 {1e3 * p99:.3f} ms")  # fmt: skip
    finally:
        router.kill()
        router.wait()


if __name__ == "__main__":
    main()
