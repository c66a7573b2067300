"""Benchmark of the operator's stop: ``fleet stop`` to zero cmd_vel at every robot, p99 over repeated stops.

For each fleet size it starts, on a free loopback port, the fleet's router (``triform router --fleet``, which holds
the stop channel), the simulated robots (``triform simfleet``), a bridge process per robot, and one process playing
every agent (for each control point a bridge sends, a command moving the robot on a small circle, so every bridge
drives its robot all the time). This process is the operator (:class:`bridge.estop.OperatorChannel`, the code of
``triform fleet stop``) and the observer. Then, ``--stops`` times: resume, wait until every robot is sent a moving
cmd_vel again, stop, and take for each robot the time from the stop's first put to the first zero cmd_vel its
bridge sends, heard on the router the simulated robots hear it on (one hop from the bridge, like them), on this
process's monotonic clock.

Reported per size: p50/p99/max over every robot and stop, p50/p99/max of the slowest robot of each stop (the
stop-to-zero of the whole fleet), and the time to the zero's own stamp (the bridge's wall clock as it sent it, the
same clock here), which leaves out the delivery; and the load average while it ran (the machine may be shared).

    .venv/bin/python bench/bench_stop.py --sizes 4 24 --stops 50 --out runs/bench-stop
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent import codec, keys
from agent.codec import ControlPoint, ControlVelocity
from agent.fleetfile import Fleet, build_fleet
from agent.transport import Received, Transport
from agent.zconfig import node_config
from bridge.estop import OperatorChannel
from simfleet.launch.fleet import write_fleet_file
from simfleet.launch.processes import ProcessFleet, free_port, wait_port

SPEED_M_S = 0.05
TURN_RAD_S = 0.5
"""The command every robot gets: SPEED_M_S along a direction turning at TURN_RAD_S (a 0.1 m circle)."""
SPACING_M = 1.0


def stop_fleet(n: int) -> Fleet:
    """``n`` Burgers on a grid ``SPACING_M`` apart, each at its target (the formation is the grid); no emulator."""
    cols = int(np.ceil(np.sqrt(n)))
    pts = np.array([(i % cols, i // cols) for i in range(n)], dtype=float) * SPACING_M
    return build_fleet(
        {
            "name": f"stop{n}",
            "formation": {"name": f"grid{n}", "agents": n, "targets": pts.tolist()},
            "robots": [
                {"name": f"tb3_{i}", "model": "burger", "start": [float(x), float(y), 0.0]}
                for i, (x, y) in enumerate(pts)
            ],
            "network": {"emulated": False},
        },
        f"stop benchmark fleet of {n}",
    )


class Agents:
    """Every robot's agent, played by one process of its own (``--play``): a moving command per control point."""

    def __init__(self, fleet: Fleet, transport: Transport) -> None:
        self.lock = threading.Lock()
        self.seq = dict.fromkeys(fleet.robot_names, 0)
        self.pubs = {r: transport.publisher(keys.command(fleet.name, r)) for r in fleet.robot_names}
        self.t0 = time.monotonic()
        for r in fleet.robot_names:
            transport.subscribe(keys.pose(fleet.name, r), self.on_pose)

    def on_pose(self, rx: Received) -> None:
        p = codec.decode(rx.payload, ControlPoint)
        a = TURN_RAD_S * (time.monotonic() - self.t0)
        with self.lock:
            self.seq[p.robot] += 1
            seq = self.seq[p.robot]
        u = ControlVelocity(
            p.robot, p.frame, time.time_ns(), seq, p.seq, codec.STATE_RUNNING,
            SPEED_M_S * math.cos(a), SPEED_M_S * math.sin(a),
        )  # fmt: skip
        self.pubs[p.robot].put(codec.encode(u))


def play(fleet_file: str) -> None:
    """``--play``: the agents of ``fleet_file`` until SIGTERM."""
    from agent.fleetfile import load_fleet
    from agent.process import stop_on_signals

    fleet = load_fleet(fleet_file)
    stop = stop_on_signals()
    with Transport(node_config(fleet.spec.zenoh, source=fleet.source), "agents", connect_timeout_s=60.0) as t:
        Agents(fleet, t)
        stop.wait()


class Observer:
    """Every robot's cmd_vel as heard (the callback only keeps the receipt time and the bytes; decoded later)."""

    def __init__(self, fleet: Fleet, transport: Transport) -> None:
        self.lock = threading.Lock()
        self.raw: dict[str, list[tuple[int, bytes]]] = {r: [] for r in fleet.robot_names}
        self.decoded: dict[str, list[tuple[int, int, bool]]] = {r: [] for r in fleet.robot_names}
        """(receipt mono ns, header stamp wall ns, moving) of each sample decoded so far."""
        self.kind = {r: fleet.robot(r).cmd_vel for r in fleet.robot_names}
        for r in fleet.robot_names:
            transport.subscribe(keys.cmd_vel(r), self.on_cmd_vel)

    def on_cmd_vel(self, rx: Received) -> None:
        with self.lock:
            self.raw[rx.key.split("/", 1)[0]].append((rx.received_ns, rx.payload))

    def _decode(self) -> None:
        for r, raw in self.raw.items():
            with self.lock:
                new = raw[len(self.decoded[r]) :]
            for t, payload in new:
                c = codec.decode_cmd_vel(payload, self.kind[r])
                self.decoded[r].append((t, c.stamp_ns, (c.linear_x, c.angular_z) != (0.0, 0.0)))

    def marks(self) -> dict[str, int]:
        with self.lock:
            return {r: len(v) for r, v in self.raw.items()}

    def all_moving_since(self, marks: dict[str, int]) -> bool:
        self._decode()
        return all(any(m for _, _, m in v[marks[r] :]) for r, v in self.decoded.items())

    def first_zero_since(self, marks: dict[str, int], t0_ns: int) -> dict[str, tuple[int, int] | None]:
        """Per robot, (receipt mono ns, stamp wall ns) of the first zero cmd_vel received at or after ``t0_ns``."""
        self._decode()
        return {
            r: next(((t, st) for t, st, m in v[marks[r] :] if t >= t0_ns and not m), None)
            for r, v in self.decoded.items()
        }


def wait(cond: Any, timeout_s: float, what: str, procs: ProcessFleet) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        procs.check_alive()
        if time.monotonic() > end:
            raise RuntimeError(f"{what} did not happen within {timeout_s:g} s")
        time.sleep(0.01)


def measure(n: int, out: Path, stops: int) -> dict[str, Any]:
    fleet = stop_fleet(n)
    run_dir = out / f"n{n}"
    router = f"tcp/127.0.0.1:{free_port()}"
    fleet_file = run_dir / "fleet.yaml"
    write_fleet_file(fleet, fleet_file, router)
    from agent.fleetfile import load_fleet

    fleet = load_fleet(str(fleet_file))
    state = run_dir / "state"
    for f in state.glob("*.json"):
        f.unlink()
    with ProcessFleet(run_dir / "logs") as procs:
        procs.start("router", "router", ["router", "--listen", router, "--fleet", str(fleet_file)])
        host, port = router.split("/", 1)[1].rsplit(":", 1)
        if not wait_port(host, int(port), 60.0):
            raise RuntimeError("the router did not listen")
        with Transport(node_config(fleet.spec.zenoh, source=fleet.source), "bench", connect_timeout_s=60.0) as t:
            alive: set[str] = set()
            t.watch_liveliness(keys.all_alive(fleet.name), lambda k, a: (alive.add if a else alive.discard)(k))
            seen = Observer(fleet, t)
            ops = OperatorChannel(fleet.name, fleet.robot_names, t)
            procs.start("simfleet", "sim", ["simfleet", "--fleet", str(fleet_file)])
            for r in fleet.robot_names:
                args = ["bridge", "--fleet", str(fleet_file), "--robot", r, "--state-dir", str(state)]
                procs.start(f"bridge-{r}", "bridge", args)
            wait(lambda: sum(k.endswith("/alive/bridge") for k in alive) == n, 300.0, "every bridge up", procs)
            player = subprocess.Popen(
                [sys.executable, __file__, "--play", str(fleet_file)],
                stdout=(run_dir / "logs" / "agents.log").open("wb"), stderr=subprocess.STDOUT,
            )  # fmt: skip
            try:
                wait(lambda: seen.all_moving_since(dict.fromkeys(fleet.robot_names, 0)), 120.0, "all driven", procs)
                heard, sent, per_stop, puts, loads = stops_of(fleet, seen, ops, procs, stops)
                ops.resume(30.0)
            finally:
                player.terminate()
                player.wait(30.0)
    return {
        "robots": n,
        "stops": stops,
        "per_robot_s": quantiles(heard),
        "every_robot_s": quantiles(per_stop),
        "per_robot_sent_s": quantiles(sent),
        "puts_per_stop_max": max(puts),
        "load_avg_1min": {"min": min(loads), "max": max(loads)},
    }


def quantiles(xs: list[float]) -> dict[str, float]:
    return {"p50": float(np.percentile(xs, 50)), "p99": float(np.percentile(xs, 99)), "max": max(xs), "n": len(xs)}


def stops_of(
    fleet: Fleet, seen: Observer, ops: OperatorChannel, procs: ProcessFleet, stops: int
) -> tuple[list[float], list[float], list[float], list[int], list[float]]:
    """``stops`` times resume, wait for motion, stop: per robot heard and sent delays (s), the slowest robot of each
    stop, the puts each stop took and the load average at each."""
    heard: list[float] = []
    sent: list[float] = []
    per_stop: list[float] = []
    puts: list[int] = []
    loads: list[float] = []
    for _ in range(stops):
        res = ops.resume(30.0)
        if not res.ok:
            raise RuntimeError(f"resume not acknowledged by {res.missing}")
        marks = seen.marks()
        wait(lambda marks=marks: seen.all_moving_since(marks), 60.0, "every robot moving", procs)
        marks = seen.marks()
        res = ops.stop(30.0)
        wall0 = time.time_ns() - (time.monotonic_ns() - res.sent_mono_ns)
        if not res.ok:
            raise RuntimeError(f"stop not acknowledged by {res.missing}")
        puts.append(res.puts)
        loads.append(os.getloadavg()[0])
        found: dict[str, tuple[int, int] | None] = {}

        def zeros(
            marks: dict[str, int] = marks, t0: int = res.sent_mono_ns, box: dict[str, tuple[int, int] | None] = found
        ) -> bool:
            box.update(seen.first_zero_since(marks, t0))
            return all(v is not None for v in box.values())

        wait(zeros, 30.0, "zero at every robot", procs)
        at = [v for v in found.values() if v is not None]
        lat = [(t - res.sent_mono_ns) / 1e9 for t, _ in at]
        heard += lat
        sent += [(st - wall0) / 1e9 for _, st in at]
        per_stop.append(max(lat))
    return heard, sent, per_stop, puts, loads


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 24])
    ap.add_argument("--stops", type=int, default=50)
    ap.add_argument("--out", type=Path, default=Path("runs/bench-stop"))
    ap.add_argument("--play", metavar="FLEET_FILE", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.play:
        play(args.play)
        return
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for n in args.sizes:
        r = measure(n, args.out, args.stops)
        results.append(r)
        a, e, s = r["per_robot_s"], r["every_robot_s"], r["per_robot_sent_s"]
        print(
            f"{n:3d} robots, {r['stops']} stops: heard per robot p50 {a['p50'] * 1e3:.1f} ms p99 {a['p99'] * 1e3:.1f} "
            f"ms max {a['max'] * 1e3:.1f} ms; every robot p50 {e['p50'] * 1e3:.1f} ms p99 {e['p99'] * 1e3:.1f} ms "
            f"max {e['max'] * 1e3:.1f} ms; sent per robot p50 {s['p50'] * 1e3:.1f} ms p99 {s['p99'] * 1e3:.1f} ms; "
            f"load {r['load_avg_1min']['min']:.1f}-{r['load_avg_1min']['max']:.1f}",
            flush=True,
        )
    (args.out / "bench_stop.json").write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
