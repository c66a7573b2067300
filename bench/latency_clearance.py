"""Experiment: does the runtime keep every pair at its clearance when messages are late, per ``safety.latency_s``?

A constant delay between robots cannot be measured by a receiver that does not trust the sender's clock (it is
absorbed into the clock offset), so the agents' prediction misses it; ``safety.latency_s`` grows each near
robot's clearance by its speed times that allowance. This runs ``triform fleet up`` of a scenario (default: the
paper's figure 3 hexagon as Burgers) through the simulated network for each (latency, loss, allowance) cell, and
reports from each run's ``summary.json`` the smallest distance minus clearance over every pair (negative: inside
the clearance), body overlaps, whether and when it formed, and the load average around the run (the machine may
be shared: starved processes are late too).

    .venv/bin/python bench/latency_clearance.py --out runs/latency-clearance
    .venv/bin/python bench/latency_clearance.py --cells 0.1,0.2,0 0.1,0.2,0.05 0.1,0.2,0.1 0,0,0.1
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import yaml

from simfleet.launch.cli import fleet_from_scenario

DEFAULT_CELLS = ["0.1,0.2,0", "0.1,0.2,0.05", "0.1,0.2,0.1", "0,0,0", "0,0,0.1"]
"""latency (s), loss, safety.latency_s (s)."""


def run_cell(
    scenario: str, latency: float, loss: float, allowance: float, out: Path, timeout_s: float, up: list[str]
) -> dict[str, Any]:
    """One ``fleet up`` of ``scenario`` with ``safety.latency_s = allowance``; the row of its summary."""
    fleet = fleet_from_scenario(scenario)
    data = fleet.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = fleet.formation.to_spec()
    data["safety"]["latency_s"] = allowance
    out.mkdir(parents=True, exist_ok=True)
    path = out / "fleet.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "triform", "fleet", "up", str(path), "--out", str(out / "run"), "--no-progress"]
    cmd += ["--latency", str(latency), "--loss", str(loss), "--timeout", str(timeout_s), *up]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s + 300)
    if r.returncode not in (0, 1) or not (out / "run" / "summary.json").exists():  # 1: it ran, did not form
        raise SystemExit(f"error: fleet up failed (latency {latency}, loss {loss}, allowance {allowance}): {r.stderr}")
    s = json.loads((out / "run" / "summary.json").read_text())
    return {
        "latency_s": latency,
        "loss": loss,
        "safety_latency_s": allowance,
        "formed": s["converged"],
        "convergence_time_s": s["convergence_time_s"],
        "clearance_m": s["clearance_m"],
        "min_pair_distance_m": s["min_pair_distance"],
        "min_clearance_margin_m": s["min_clearance_margin_m"],
        "footprint_overlaps": s["footprint_overlaps"],
        "safety_active_steps": s["safety_active_steps"],
        "wall_s": time.monotonic() - t0,
        "load_before": load0,
        "load_after": os.getloadavg()[0],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="fig3-hexagon-scattered")
    ap.add_argument("--cells", nargs="+", default=DEFAULT_CELLS, help="latency,loss,safety.latency_s per cell")
    ap.add_argument("--timeout", type=float, default=90.0, help="each run's timeout (s)")
    ap.add_argument("--repeats", type=int, default=1, help="runs per cell (the robots' start is the same each time)")
    ap.add_argument("--out", type=Path, default=Path("runs/latency-clearance"))
    ap.add_argument("--up", default="", help="more `fleet up` options, one string (--up '--pack 5 --together')")
    a = ap.parse_args()
    rows = []
    todo = [(k, rep, cell) for k, cell in enumerate(a.cells, 1) for rep in range(a.repeats)]
    for i, (k, rep, cell) in enumerate(todo, 1):
        latency, loss, allowance = (float(x) for x in cell.split(","))
        print(f"[{i}/{len(todo)}] latency {latency} s, loss {loss}, safety.latency_s {allowance} s", flush=True)
        where = a.out / (f"cell-{k}" if a.repeats == 1 else f"cell-{k}-run-{rep + 1}")
        rows.append(
            {
                "cell": k,
                "run": rep + 1,
                **run_cell(a.scenario, latency, loss, allowance, where, a.timeout, a.up.split()),
            }
        )
        r = rows[-1]
        print(
            f"    margin {r['min_clearance_margin_m'] * 100:+.1f} cm (clearance {r['clearance_m']:.3f} m), "
            f"formed {r['formed']} at {r['convergence_time_s']}, load {r['load_before']:.1f}->{r['load_after']:.1f}",
            flush=True,
        )
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "latency-clearance.json").write_text(json.dumps({"scenario": a.scenario, "rows": rows}, indent=1) + "\n")
    print(f"\n{'latency s':>9} {'loss':>5} {'allow s':>7} {'margin cm':>9} {'formed':>6} {'t s':>6} {'load':>5}")
    for r in rows:
        t = "-" if r["convergence_time_s"] is None else f"{r['convergence_time_s']:.1f}"
        print(
            f"{r['latency_s']:>9g} {r['loss']:>5g} {r['safety_latency_s']:>7g} "
            f"{r['min_clearance_margin_m'] * 100:>+9.1f} {r['formed']!s:>6} {t:>6} {r['load_after']:>5.1f}"
        )
    print(f"wrote {a.out / 'latency-clearance.json'}")


if __name__ == "__main__":
    main()
