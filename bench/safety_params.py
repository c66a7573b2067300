"""The safety filter's settings against the formations' basins: Monte-Carlo success per setting, same starts.

Runs the Monte-Carlo experiment of ``triform experiment montecarlo`` (proposed method, random starts, the batch
simulator) once per named variant of the filter's settings (``agent.safetyspec.SafetySpec`` fields over the
defaults; ``{"enabled": false}`` is the law alone), every variant from the same seeds, so the same trials start
from the same places. Prints and writes, per variant, success with its 95% Wilson interval, stuck and unsettled
trials, trials below clearance and the median convergence time. The defaults' history (docs/safety.md) comes
from it:

    PYTHONPATH=$PWD .venv/bin/python bench/safety_params.py hexagon --trials 2000 \\
        --variants '{"law alone": {"enabled": false}, "before": {"gamma": 15, "stall_hold_s": 0.5}, "now": {}}'
    ... rectangle --robot burger --duration 60 --trials 500 --variants ...
    ... rectangle --latency 0.1 --trials 1000 --variants ...
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import triform  # noqa: F401  (numpy's CPU dispatch pinned before numpy loads)
from agent.safetyspec import SafetySpec
from simfleet.batch.spec import NetworkSpec
from simfleet.experiments import runs
from simfleet.world.scenario import RobotSpec

LARGE = re.compile(r"(grid|disk|letter)-(\d+)")
"""A large formation by shape and size (``disk-30``): `triform experiment large`'s, from random starts."""
ROBOTS = {"holonomic": RobotSpec(), "burger": RobotSpec(model="unicycle", L=0.05, v_max=0.22, w_max=2.84)}


def variant_common(trials: int, robot: RobotSpec, duration: float, seed: int, settings: dict[str, Any]) -> Any:
    @dataclasses.dataclass(frozen=True)
    class WithSettings(runs.Common):
        def safety_spec(self) -> SafetySpec:
            return SafetySpec(**settings)

    return WithSettings(trials=trials, seed=seed, robot=robot, duration=duration, fresh=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("formation", help="a formation file, a name in configs/formations, or SHAPE-N (disk-30)")
    ap.add_argument("--variants", required=True, help='JSON: {"name": {SafetySpec field: value}, ...}')
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--robot", choices=sorted(ROBOTS), default="holonomic")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--latency", type=float, help="network latency (s) of every link (default: no network model)")
    ap.add_argument("--loss", type=float, help="probability that a message is lost (default: no network model)")
    ap.add_argument("--out", type=Path, help="write the report (JSON) here")
    a = ap.parse_args()
    variants: dict[str, dict[str, Any]] = json.loads(a.variants)
    faults = a.latency is not None or a.loss is not None
    net = NetworkSpec(latency_s=a.latency or 0.0, loss=a.loss or 0.0, measured=True) if faults else None
    if net is not None and LARGE.fullmatch(a.formation):
        raise SystemExit("error: --latency and --loss: large formations run without the network model here")
    report: dict[str, Any] = {"command": " ".join(sys.argv), "variants": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, settings in variants.items():
            c = variant_common(a.trials, ROBOTS[a.robot], a.duration, a.seed, settings)
            folder = Path(tmp) / f"v{len(report['variants'])}"
            if (m := LARGE.fullmatch(a.formation)) is not None:  # a large formation, as `triform experiment large`
                res = runs.large(folder, c, (int(m[2]),), (m[1],), ("proposed",))  # type: ignore[arg-type]
            else:
                res = runs.montecarlo(a.formation, folder, c, ("proposed",), ("random",), network=net)
            g = res["groups"][0]["summary"]
            t = g["convergence_time_s"]
            row = {
                "settings": SafetySpec(**settings).model_dump(),
                "trials": g["trials"],
                "success": g["success"]["rate"],
                "success_ci": [g["success"]["lo"], g["success"]["hi"]],
                "stuck": g["stuck"]["k"],
                "unsettled": g["unsettled"]["k"],
                "below_clearance": g["below_clearance"]["k"],
                "t_conv_p50_s": t["p50"] if t else None,
            }
            report["variants"][name] = row
            ci = row["success_ci"]
            print(f"{a.formation} {a.robot} {name}: success {100 * row['success']:.2f}% [{100 * ci[0]:.1f}, "
                  f"{100 * ci[1]:.1f}], stuck {row['stuck']}, unsettled {row['unsettled']}, below clearance "
                  f"{row['below_clearance']}, t conv p50 {row['t_conv_p50_s']}", flush=True)  # fmt: skip
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
