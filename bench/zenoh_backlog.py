"""What a subscriber keeps when its callback falls behind: every sample, or (``newest``) the latest only.

A router and two sessions on loopback in this process; one puts ``--count`` samples back to back, the other's
callback takes ``--callback-ms`` each, first through a plain subscription (:meth:`agent.transport.Transport.subscribe`),
then through a newest-only one (``newest=True``). Prints, for each, how many samples the callback was called with
and when (s after the first put) the last call came.

    .venv/bin/python bench/zenoh_backlog.py --count 1000 --callback-ms 5
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.transport import Received
from tests.loopback import client, must_happen, router_session


def run(count: int, callback_s: float, newest: bool) -> dict[str, float | int | bool]:
    calls: list[float] = []

    def slow(rx: Received) -> None:
        time.sleep(callback_s)
        calls.append(time.monotonic())

    with router_session() as ep, client(ep, "slow") as a, client(ep, "fast") as b:
        a.subscribe("bench/state", slow, newest=newest)
        pub = b.publisher("bench/state")
        must_happen(pub.matching, what="the subscription")
        t0 = time.monotonic()
        for k in range(count):
            pub.put(k.to_bytes(4, "little"))
        put_s = time.monotonic() - t0
        quiet = 0
        while quiet < 5:  # until no call came for five callback times
            n = len(calls)
            time.sleep(max(callback_s, 0.01) * 5)
            quiet = quiet + 1 if len(calls) == n else 0
    return {
        "newest": newest,
        "puts_s": round(put_s, 4),
        "calls": len(calls),
        "last_call_after_s": round(calls[-1] - t0, 3) if calls else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--callback-ms", type=float, default=5.0)
    a = ap.parse_args()
    out = [run(a.count, a.callback_ms / 1000.0, newest) for newest in (False, True)]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
