"""A Monte-Carlo run on a Dask cluster against the same run on this machine's own pool, trial for trial.

``triform experiment montecarlo hexagon --method proposed --trials N`` (safety filter on) runs twice as real
subprocesses, into fresh folders: once as usual, once with ``--cluster ADDRESS`` (default ``local``: a cluster of
this machine's processes, two single-threaded workers on loopback; or a running scheduler's address). Every record
of ``trials.jsonl`` but its wall and CPU times must be the same; the report gives the count of differing trials
(0 expected), both wall times and their ratio. Run from the repository root:

    .venv/bin/python bench/cluster_vs_local.py --trials 10000 --out docs/performance/cluster-vs-local.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TIMES = ("wall_s", "cpu_s")


def run(trials: int, duration: float, folder: Path, cluster: str | None) -> float:
    cmd = [sys.executable, "-m", "triform", "experiment", "montecarlo", "hexagon", "--method", "proposed",
           "--trials", str(trials), "--duration", f"{duration:g}", "--fresh", "--out", str(folder),
           *(["--cluster", cluster] if cluster else [])]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    print("running:", " ".join(cmd[2:]), flush=True)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, env=env)
    return time.perf_counter() - t0


def records(folder: Path) -> dict[tuple[str, int], dict[str, Any]]:
    out = {}
    for line in (folder / "trials.jsonl").read_text().splitlines():
        r = {k: v for k, v in json.loads(line).items() if k not in TIMES}
        out[(r["group"], r["trial"])] = r
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=10000)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--cluster", default="local", help="a Dask scheduler's address, or local")
    ap.add_argument("--out", type=Path, help="write the report (JSON) here")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        here, there = Path(tmp) / "local", Path(tmp) / "cluster"
        wall_local = run(a.trials, a.duration, here, None)
        wall_cluster = run(a.trials, a.duration, there, a.cluster)
        mine, theirs = records(here), records(there)
    differ = sorted(k[1] for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
    successes = sum(r["success"] for r in mine.values())
    report = {
        "command": f"triform experiment montecarlo hexagon --method proposed --trials {a.trials} --duration "
        f"{a.duration:g} [--cluster {a.cluster}]",
        "cluster": a.cluster,
        "trials": len(mine),
        "trials_cluster": len(theirs),
        "differing_trials": len(differ),
        "first_differing": differ[:10],
        "successes": successes,
        "wall_local_s": round(wall_local, 2),
        "wall_cluster_s": round(wall_cluster, 2),
        "cluster_over_local": round(wall_cluster / wall_local, 3),
        "load_avg_after": os.getloadavg()[0],
    }
    print(json.dumps(report, indent=1))
    if a.out:
        a.out.write_text(json.dumps(report, indent=1) + "\n")
    if differ or len(mine) != a.trials:
        sys.exit(1)


if __name__ == "__main__":
    main()
