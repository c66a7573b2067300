"""Benchmark of the operator's stop: ``fleet stop`` to zero cmd_vel at every robot, p99 over repeated stops.

For each fleet size it starts, on a free loopback port, the fleet's router (``triform router --fleet``, which holds
the stop channel), the simulated robots (``triform simfleet``) and a bridge process per robot. This process plays
every agent (for each control point a bridge sends, a command moving the robot on a small circle, so every bridge
drives its robot all the time) and the operator (:class:`bridge.estop.OperatorChannel`, the code of ``triform fleet
stop``). Then, ``--stops`` times: resume, wait until every robot is sent a moving cmd_vel again, stop, and take
for each robot the time from the stop's first put to the first zero cmd_vel its bridge sends, heard on the router
the simulated robots hear it on (one hop from the bridge, like them), on this process's monotonic clock.

Reported per size: p50/p99/max over every robot and stop, and p50/p99/max of the slowest robot of each stop (the
stop-to-zero of the whole fleet).

    .venv/bin/python bench/bench_stop.py --sizes 4 24 --stops 50 --out runs/bench-stop
"""

from __future__ import annotations

import argparse
import json
import math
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
    """Every robot's agent, played here: a moving command for each control point, and every cmd_vel heard."""

    def __init__(self, fleet: Fleet, transport: Transport) -> None:
        self.fleet, self.t = fleet, transport
        self.lock = threading.Lock()
        self.cmd: dict[str, list[tuple[int, bool]]] = {r: [] for r in fleet.robot_names}
        self.seq = dict.fromkeys(fleet.robot_names, 0)
        self.pubs = {r: transport.publisher(keys.command(fleet.name, r)) for r in fleet.robot_names}
        self.t0 = time.monotonic()
        for r in fleet.robot_names:
            transport.subscribe(keys.pose(fleet.name, r), self.on_pose)
            kind = fleet.robot(r).cmd_vel
            transport.subscribe(keys.cmd_vel(r), lambda rx, r=r, kind=kind: self.on_cmd_vel(r, kind, rx))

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

    def on_cmd_vel(self, robot: str, kind: codec.CmdVelType, rx: Received) -> None:
        c = codec.decode_cmd_vel(rx.payload, kind)
        with self.lock:
            self.cmd[robot].append((rx.received_ns, (c.linear_x, c.angular_z) != (0.0, 0.0)))

    def marks(self) -> dict[str, int]:
        with self.lock:
            return {r: len(v) for r, v in self.cmd.items()}

    def all_moving_since(self, marks: dict[str, int]) -> bool:
        with self.lock:
            return all(any(m for _, m in v[marks[r] :]) for r, v in self.cmd.items())

    def first_zero_since(self, marks: dict[str, int], t0_ns: int) -> dict[str, int | None]:
        with self.lock:
            out: dict[str, int | None] = {}
            for r, v in self.cmd.items():
                out[r] = next((t for t, m in v[marks[r] :] if t >= t0_ns and not m), None)
            return out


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
            agents = Agents(fleet, t)
            ops = OperatorChannel(fleet.name, fleet.robot_names, t)
            procs.start("simfleet", "sim", ["simfleet", "--fleet", str(fleet_file)])
            for r in fleet.robot_names:
                args = ["bridge", "--fleet", str(fleet_file), "--robot", r, "--state-dir", str(state)]
                procs.start(f"bridge-{r}", "bridge", args)
            wait(lambda: sum(k.endswith("/alive/bridge") for k in alive) == n, 300.0, "every bridge up", procs)
            wait(lambda: agents.all_moving_since(dict.fromkeys(fleet.robot_names, 0)), 120.0, "all driven", procs)
            per_robot: list[float] = []
            per_stop: list[float] = []
            puts: list[int] = []
            for _ in range(stops):
                res = ops.resume(30.0)
                if not res.ok:
                    raise RuntimeError(f"resume not acknowledged by {res.missing}")
                marks = agents.marks()
                wait(lambda marks=marks: agents.all_moving_since(marks), 60.0, "every robot moving", procs)
                marks = agents.marks()
                res = ops.stop(30.0)
                if not res.ok:
                    raise RuntimeError(f"stop not acknowledged by {res.missing}")
                puts.append(res.puts)
                found: dict[str, int | None] = {}

                def zeros(
                    marks: dict[str, int] = marks, t0: int = res.sent_mono_ns, box: dict[str, int | None] = found
                ) -> bool:
                    box.update(agents.first_zero_since(marks, t0))
                    return all(v is not None for v in box.values())

                wait(zeros, 30.0, "zero at every robot", procs)
                lat = [((v or 0) - res.sent_mono_ns) / 1e9 for v in found.values()]
                per_robot += lat
                per_stop.append(max(lat))
            ops.resume(30.0)
    q = [50, 99]
    return {
        "robots": n,
        "stops": stops,
        "per_robot_s": {"p50": float(np.percentile(per_robot, q[0])), "p99": float(np.percentile(per_robot, q[1])),
                        "max": float(max(per_robot)), "n": len(per_robot)},
        "every_robot_s": {"p50": float(np.percentile(per_stop, q[0])), "p99": float(np.percentile(per_stop, q[1])),
                          "max": float(max(per_stop)), "n": len(per_stop)},
        "puts_per_stop_max": max(puts),
    }  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 24])
    ap.add_argument("--stops", type=int, default=50)
    ap.add_argument("--out", type=Path, default=Path("runs/bench-stop"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for n in args.sizes:
        r = measure(n, args.out, args.stops)
        results.append(r)
        a, e = r["per_robot_s"], r["every_robot_s"]
        print(
            f"{n:3d} robots, {r['stops']} stops: per robot p50 {a['p50'] * 1e3:.1f} ms p99 {a['p99'] * 1e3:.1f} ms "
            f"max {a['max'] * 1e3:.1f} ms; every robot p50 {e['p50'] * 1e3:.1f} ms p99 {e['p99'] * 1e3:.1f} ms "
            f"max {e['max'] * 1e3:.1f} ms",
            flush=True,
        )
    (args.out / "bench_stop.json").write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
