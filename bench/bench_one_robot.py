"""One robot's control loop in the runtime's own code, hot, per call: what an agent and a bridge compute.

The agent evaluates the law and the safety filter's rows on a handful of numbers, where numpy's cost per call
(about a microsecond, whatever the size) is most of the work: each piece is timed as the agent runs it now, on
Python floats, against its numpy form in the same run (the same functions on arrays, the same bits). Then the
whole paths of the runtime, without transport: the agent core's step with its inputs (a control point and its
neighbours' relative positions decoded and judged, then the law, the filter and the state), the bridge's odometry
to control point and command to cmd_vel. The runtime's own stages (``bench_runtime.py``) are longer: there each
call starts cold, in a process that sleeps between messages, beside the other processes of the fleet.

    .venv/bin/python bench/bench_one_robot.py --against 7d06c6c --out docs/runtime/bench-one-robot.json

``--against REV`` also runs the whole paths with an earlier commit's code (this file copied into a temporary git
worktree of it), alternating with this tree's, twice each, and reports the best of each and their ratio.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_law import best_of, write_result

from agent import codec, kinematics, law
from agent.codec import ControlPoint, ControlVelocity, RelativePosition
from agent.fleetfile import build_fleet
from agent.kinematics import control_point_velocity, unicycle_command
from agent.node import AgentCore, LocalView
from agent.safety import barrier_row
from bridge.link import OdometrySample
from bridge.tb3 import BridgeSettings, Placement, Tb3Bridge
from tests.bridge.test_tb3 import FakeLink

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000


def us_of(fn: Callable[[], object], reps: int, rounds: int = 7) -> float:
    """:func:`bench_law.best_of` in microseconds."""
    return 1e6 * best_of(fn, reps, rounds)


def law_inputs(n: int, m: int) -> dict[str, Any]:
    """An agent's view of ``n`` neighbours and ``m`` triplets, as arrays and as Python floats."""
    rng = np.random.default_rng(n)
    lv = rng.normal(0.0, 0.5, (n, 2))
    k, alpha = rng.uniform(0.1, 0.9, n), np.ones(n)
    tj, tk = np.arange(m) % n, (np.arange(m) + 1) % n
    gain, area = np.full(m, 2.0), np.full(m, 0.1)
    return {
        "arrays": (lv, k, alpha, 0.2, lv[tj], lv[tk], gain, area),
        "floats": ([(x, y) for x, y in lv.tolist()], k.tolist(), alpha.tolist(), 0.2, tj.tolist(), tk.tolist(),
                   gain.tolist(), area.tolist()),
    }  # fmt: skip


def pieces() -> dict[str, dict[str, float]]:
    """us per call of each piece, numpy against Python floats."""
    out: dict[str, dict[str, float]] = {}
    for n, m in ((3, 2), (6, 6)):
        a = law_inputs(n, m)
        got, want = law.agent_velocity_floats(*a["floats"]), law.agent_velocity(*a["arrays"])
        if np.array(got).tobytes() != want.tobytes():
            raise SystemExit("the law on floats differs from the law on arrays")
        out[f"law, {n} neighbours and {m} triplets"] = {
            "numpy": us_of(lambda a=a: law.agent_velocity(*a["arrays"]), 2000),
            "floats": us_of(lambda a=a: law.agent_velocity_floats(*a["floats"]), 2000),
        }
    u, th = np.array([0.12, -0.05]), np.array(0.7)
    c, s = math.cos(0.7), math.sin(0.7)

    def numpy_command() -> object:
        v, w = unicycle_command(u, th, 0.05, 0.22, 2.84)
        return control_point_velocity(v, w, th, 0.05)

    out["command and the velocity it drives"] = {
        "numpy": us_of(numpy_command, 5000),
        "floats": us_of(lambda: kinematics.driven_velocity_xy(0.12, -0.05, c, s, 0.05, 0.22, 2.84), 5000),
    }
    rel = np.random.default_rng(1).normal(0.0, 0.6, (4, 2))
    clr = np.full(4, 0.36)
    relf, clrf = [(x, y) for x, y in rel.tolist()], clr.tolist()

    def numpy_rows() -> object:
        ax, ay, b = barrier_row(rel[:, 0], rel[:, 1], clr, 5.0, 0.5)
        return bool((ax * 0.1 + ay * 0.05 < b - 1e-9).any())

    def float_rows() -> object:
        rows = [barrier_row(x, y, cl, 5.0, 0.5) for (x, y), cl in zip(relf, clrf, strict=True)]  # type: ignore[arg-type]
        return any(ax * 0.1 + ay * 0.05 < b - 1e-9 for ax, ay, b in rows)

    out["safety filter rows, 4 robots in range"] = {
        "numpy": us_of(numpy_rows, 5000),
        "floats": us_of(float_rows, 5000),
    }
    return out


def agent_step() -> dict[str, float]:
    """The agent core's step with its inputs, on a 4-robot square with the safety filter on (us per step)."""
    f = build_fleet(
        {"name": "sq", "formation": "square", "robots": [{"name": f"tb3_{i}", "start": [float(i), 0.0, 0.0]}
                                                          for i in range(4)]},
        "bench",
    )  # fmt: skip
    names = list(f.robot_names)
    core = AgentCore(LocalView.from_fleet(f, "tb3_1"))
    p = [(0.0, 0.0), (1.0, 0.1), (1.1, 1.0), (0.1, 1.2)]
    seq = [0]
    mono = [10 * 1_000_000_000]
    raws: dict[int, tuple[bytes, list[tuple[str, bytes]]]] = {}

    def inputs(k: int) -> tuple[bytes, list[tuple[str, bytes]]]:
        stamp = T0 + k * 50 * MS
        pose = codec.encode(ControlPoint("tb3_1", "fleet", stamp, k, *p[1], 0.3))
        nbrs = [(n, codec.encode(RelativePosition(n, "fleet", stamp, k, *p[names.index(n)]))) for n in
                core.view.neighbours]  # fmt: skip
        return pose, nbrs

    for k in range(1, 30001):
        raws[k] = inputs(k)

    def feed() -> None:
        seq[0] += 1
        mono[0] += 50 * MS
        pose, nbrs = raws[seq[0]]
        now = mono[0]
        core.on_pose(pose, now, T0 + now)
        for n, raw in nbrs:
            core.on_neighbour(n, raw, now, T0 + now)

    def step() -> object:
        feed()
        cmd, _ = core.step(mono[0], T0 + mono[0])
        if cmd.state != codec.STATE_RUNNING:
            raise SystemExit(f"the agent is not running: {codec.AGENT_STATES[cmd.state]}")
        return cmd

    step_us = us_of(step, 3000, rounds=5)
    feed_us = us_of(feed, 3000, rounds=3)
    return {"inputs and step": step_us, "inputs alone": feed_us, "step alone": step_us - feed_us}


def bridge_paths() -> dict[str, float]:
    """The bridge's odometry -> control point and command -> cmd_vel (us per call)."""
    clock = [0, T0]
    s = BridgeSettings("sq", "tb3_0", "fleet", Placement(1.0, 2.0, 0.5), L=0.05, v_max=0.22, w_max=2.84)
    link = FakeLink()
    b = Tb3Bridge(s, link, lambda raw: None, lambda: clock[1], lambda: clock[0])  # type: ignore[arg-type]
    k = [0]

    def odom() -> None:
        k[0] += 1
        clock[0] += 50 * MS
        clock[1] += 50 * MS
        b.on_odometry(OdometrySample(0.001 * (k[0] % 10), 0.0, 0.01, 0.0, 0.0, clock[1], clock[0]))

    def cmd() -> None:
        odom()
        raw = codec.encode(ControlVelocity("tb3_0", "fleet", clock[1], k[0], k[0], codec.STATE_RUNNING, 0.05, 0.02))
        b.on_command(raw, clock[0])

    odom_us = us_of(odom, 3000, rounds=5)
    both_us = us_of(cmd, 3000, rounds=5)
    if not link.sent:
        raise SystemExit("the bridge sent no command")
    return {"odometry to control point": odom_us, "command to cmd_vel": both_us - odom_us}


ROOT = Path(__file__).resolve().parents[1]


def against(rev: str, rounds: int = 2) -> dict[str, dict[str, float]]:
    """The whole paths (us, best of ``rounds`` runs each, alternating) with ``rev``'s code and with this tree's."""
    best: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="one-robot-") as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(old), rev], check=True)
        try:
            shutil.copy(Path(__file__), old / "bench" / Path(__file__).name)
            for r in range(rounds):
                for label, tree in (("before", old), ("after", ROOT)):
                    out = Path(tmp) / f"{label}-{r}.json"
                    cmd = [sys.executable, str(tree / "bench" / Path(__file__).name), "--paths-only", "--out", str(out)]
                    subprocess.run(cmd, cwd=tree, env=dict(os.environ, PYTHONPATH=str(tree)), check=True,
                                   stdout=subprocess.DEVNULL)  # fmt: skip
                    got = json.loads(out.read_text())
                    for name, v in {**got["agent"], **got["bridge"]}.items():
                        row = best.setdefault(name, {})
                        row[label] = min(row.get(label, math.inf), v)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False)
    for row in best.values():
        row["x"] = row["before"] / row["after"]
    return best


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--paths-only", action="store_true", help="only the agent's and the bridge's whole paths (runs on "
                    "earlier trees too: copy this file into one)")  # fmt: skip
    ap.add_argument("--against", metavar="REV", help="also the whole paths with this earlier commit's code")
    args = ap.parse_args(argv)
    load_before = os.getloadavg()[0]
    p = {} if args.paths_only else pieces()
    print(f"{'us per call':>44s}  {'numpy':>8s}  {'floats':>8s}  {'x':>6s}")
    for name, r in p.items():
        r["x"] = r["numpy"] / r["floats"]
        print(f"{name:>44s}  {r['numpy']:8.2f}  {r['floats']:8.2f}  {r['x']:6.1f}")
    a, br = agent_step(), bridge_paths()
    for name, v in {**{f"agent: {n}": x for n, x in a.items()}, **{f"bridge: {n}": x for n, x in br.items()}}.items():
        print(f"{name:>44s}  {v:8.2f} us")
    result: dict[str, Any] = {"pieces": p, "agent": a, "bridge": br}
    if args.against:
        print(f"the whole paths with {args.against}'s code and with this tree's (us, best of 2 runs each):")
        cmp = against(args.against)
        for name, r in cmp.items():
            print(f"{name:>44s}  {r['before']:8.2f}  {r['after']:8.2f}  {r['x']:6.2f}")
        result["against"] = {"rev": args.against, "paths": cmp}
    return write_result(result, load_before, args.out)


if __name__ == "__main__":
    main()
