"""What receiving an agent's traffic costs a process before any of the agent's code runs: zenoh-python, layer by layer.

Processes on loopback: a router (a Python session in router mode), a publisher putting ``--rate`` samples a second
of 120 bytes (a relative position's size) round-robin on six keys, as the five other robots of the figure 3
hexagon and an agent's own control point do (``--rate 120`` is the traffic ``bench/thread_cpu.py --floor`` gives an
agent), and one client process per delivery style, each subscribing those six keys:

- ``idle``: a session with no subscription (what an open session costs);
- ``zenoh only``: one subscription with a ring channel that Python never reads: Zenoh's own receive path in Rust,
  no sample ever taken to Python;
- ``callback``: a subscription per key with a Python callback (zenoh-python's default: a Python thread per
  subscription, fed by the network thread), which takes each sample's payload and key into Python;
- ``callback on the network thread``: the same callbacks run by the network thread itself (``indirect=False``);
- ``one pattern``: one subscription of ``floor/*`` with a callback.

Over ``--window`` seconds it reads, per thread of each process, its CPU time (``/proc/PID/task/TID/schedstat``, in
ns) and its wakeups (voluntary context switches); prints % of a core and microseconds of CPU per sample, and the
threads woken about once per sample, for each ``--rates`` value.

    .venv/bin/python bench/zenoh_floor.py --rates 30 120 480 --out docs/runtime/zenoh-floor.json
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

KEYS = 6
ROUTER = r"""
import sys, zenoh
s = zenoh.open(zenoh.Config.from_json5(sys.argv[1]))
print("ready", flush=True)
sys.stdin.read()
"""
PUBLISHER = r"""
import sys, time, zenoh
s = zenoh.open(zenoh.Config.from_json5(sys.argv[1]))
rate, keys = float(sys.argv[2]), int(sys.argv[3])
pubs = [s.declare_publisher(f"floor/k{i}", express=True) for i in range(keys)]
print("ready", flush=True)
t, n = time.monotonic(), 0
while True:
    pubs[n % keys].put(bytes(120))
    n += 1
    t += 1.0 / rate
    d = t - time.monotonic()
    if d > 0:
        time.sleep(d)
"""
SUBSCRIBER = r"""
import sys, time, zenoh
s = zenoh.open(zenoh.Config.from_json5(sys.argv[1]))
style, keys = sys.argv[2], [f"floor/k{i}" for i in range(int(sys.argv[3]))]
def taken(x):
    return x.payload.to_bytes(), str(x.key_expr), time.monotonic_ns()
if style == "zenoh only":
    subs = [s.declare_subscriber("floor/*", zenoh.handlers.RingChannel(1))]
elif style == "callback":
    subs = [s.declare_subscriber(k, taken) for k in keys]
elif style == "callback on the network thread":
    subs = [s.declare_subscriber(k, zenoh.handlers.Callback(taken, indirect=False)) for k in keys]
elif style == "one pattern":
    subs = [s.declare_subscriber("floor/*", taken)]
print("ready", flush=True)
sys.stdin.read()
"""
STYLES = ("idle", "zenoh only", "callback", "callback on the network thread", "one pattern")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def config(mode: str, port: int) -> str:
    from agent.zconfig import config_dict

    endpoint = f"tcp/127.0.0.1:{port}"
    if mode == "router":
        return json.dumps(config_dict("router", listen=[endpoint]))
    return json.dumps(config_dict("client", connect=[endpoint]))


def start(code: str, *args: str) -> subprocess.Popen[str]:
    p = subprocess.Popen([sys.executable, "-c", code, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    if p.stdout.readline().strip() != "ready":
        raise SystemExit(f"a helper process did not start (exit {p.wait()})")
    return p


def threads(pid: int) -> dict[str, tuple[str, float, int]]:
    """Per thread id: its name, CPU seconds so far and voluntary context switches (its wakeups)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            base = f"/proc/{pid}/task/{tid}"
            name = Path(f"{base}/comm").read_text().strip()
            on_cpu_ns = int(Path(f"{base}/schedstat").read_text().split()[0])
            status = Path(f"{base}/status").read_text().splitlines()
            woken = next(int(line.split()[1]) for line in status if line.startswith("voluntary_ctxt_switches"))
            out[tid] = (name, on_cpu_ns * 1e-9, woken)
        except (FileNotFoundError, ProcessLookupError):
            continue
    return out


def measure(rate: float, window: float) -> dict[str, Any]:
    """Every style's process CPU and threads over ``window`` s with the publisher at ``rate`` samples/s."""
    port = free_port()
    procs = [start(ROUTER, config("router", port))]
    try:
        subs = {st: start(SUBSCRIBER, config("client", port), st, str(KEYS)) for st in STYLES}
        procs += subs.values()
        procs.append(start(PUBLISHER, config("client", port), str(rate), str(KEYS)))
        time.sleep(1.0)  # routes declared and the first samples through before the window opens
        before = {st: threads(p.pid) for st, p in subs.items()}
        t0 = time.monotonic()
        time.sleep(window)
        after = {st: threads(p.pid) for st, p in subs.items()}
        dt = time.monotonic() - t0
    finally:
        for p in procs:
            p.kill()
            p.wait()
    out: dict[str, Any] = {}
    for st in STYLES:
        rows: list[dict[str, Any]] = []
        for tid, (name, cpu, woken) in after[st].items():
            if tid in before[st]:
                rows.append({"thread": name, "cpu_pct": 100 * (cpu - before[st][tid][1]) / dt,
                             "wakeups_per_s": (woken - before[st][tid][2]) / dt})  # fmt: skip
        pct = sum(r["cpu_pct"] for r in rows)
        out[st] = {"cpu_pct": pct, "cpu_us_per_sample": pct / 100 * 1e6 / rate, "threads": rows}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rates", type=float, nargs="+", default=[30.0, 120.0, 480.0], help="samples a second")
    ap.add_argument("--window", type=float, default=15.0, help="seconds measured per rate")
    ap.add_argument("--out", type=Path, help="write the report (JSON) here")
    a = ap.parse_args()
    report: dict[str, Any] = {"command": " ".join(["bench/zenoh_floor.py", *sys.argv[1:]]), "window_s": a.window,
                              "load_before": os.getloadavg()[0], "rates": {}}  # fmt: skip
    for rate in a.rates:
        print(f"{rate:g} samples/s, {a.window:g} s ...", flush=True)
        r = measure(rate, a.window)
        report["rates"][f"{rate:g}"] = r
        for st in STYLES:
            busy = ", ".join(f"{t['thread']} {t['wakeups_per_s']:.0f}/s" for t in r[st]["threads"]
                             if t["wakeups_per_s"] > 0.5 * rate)  # fmt: skip
            per = "" if st == "idle" else f", {r[st]['cpu_us_per_sample']:6.1f} us per sample"
            print(f"  {st:31s} {r[st]['cpu_pct']:5.2f}% of a core{per}"
                  f"{'  (woken per sample: ' + busy + ')' if busy else ''}")  # fmt: skip
    report["load_after"] = os.getloadavg()[0]
    if a.out:
        a.out.write_text(json.dumps(report, indent=1) + "\n")
        print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
