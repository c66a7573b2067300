"""Cross-check of the batch simulator against the multi-process runtime (``triform fleet up``).

For a few (loss, latency) points, one scenario runs (a) as real processes through ``triform fleet up
SCENARIO --loss L --latency D`` (the scenario's unicycle version: Waffle Pi, L = 0.05 m, 0.2 m/s, 0.9 rad/s,
agents at 20 Hz over Zenoh, the network emulator dropping and delaying relative-position messages), and (b) in
the batch simulator with the same robot, start, loss and latency, measurements sampled at the agents' rate,
over many loss seeds. They agree at a point when the fleet's outcome is the batch's majority outcome and the
fleet's convergence time lies within the batch's range over its seeds widened by ``margin_s`` on each side:
the runtime adds its own delays (odometry and commands at 20 Hz, loopback transport, scheduling on a shared
machine), which the batch model does not have.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from agent.defaults import AGENT_HZ, PAPER_ROBOT
from agent.errors import ConfigError
from agent.files import write_json
from agent.metrics import convergence_time
from simfleet.batch.run import run_batch
from simfleet.batch.spec import BatchSpec, NetworkSpec
from simfleet.sim.summary import classify
from simfleet.world.scenario import RobotSpec, load_scenario

FLEET_ROBOT = RobotSpec(model="unicycle", L=PAPER_ROBOT.L, v_max=PAPER_ROBOT.v_max, w_max=PAPER_ROBOT.w_max)
"""What ``triform fleet up`` makes of a scenario's robots (Waffle Pi under the paper's limits)."""


def fleet_command_available() -> bool:
    """Whether this installation has ``triform fleet up``."""
    try:
        from simfleet.launch import cli as fleet_cli  # noqa: F401
    except ImportError:
        return False
    return True


def run_fleet(scenario: str, loss: float, latency_s: float, out: Path, timeout_s: float) -> dict[str, Any]:
    """``triform fleet up`` as a child process; its ``summary.json``."""
    cmd = [sys.executable, "-m", "triform", "fleet", "up", scenario, "--loss", f"{loss:g}", "--latency",
           f"{latency_s:g}", "--out", str(out), "--timeout", f"{timeout_s:g}", "--no-progress"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s + 120.0)
    summary = out / "summary.json"
    if proc.returncode != 0 or not summary.is_file():
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        raise ConfigError(scenario, [f"triform fleet up failed (exit {proc.returncode}): {' | '.join(tail)}"])
    data: dict[str, Any] = json.loads(summary.read_text())
    return data


def batch_twin(scenario: str, loss: float, latency_s: float, seeds: int, duration: float) -> dict[str, Any]:
    """The scenario's fleet version in the batch simulator over ``seeds`` loss seeds."""
    sc = load_scenario(scenario)
    spec = replace(
        BatchSpec.from_scenario(sc, network=NetworkSpec(latency_s=latency_s, loss=loss, measured=True)),
        robot=FLEET_ROBOT,
        dt=1.0 / AGENT_HZ,
        duration=duration,
    )
    pose = np.repeat(sc.start_pose[None], seeds, axis=0)
    run = run_batch(spec, pose, np.arange(1, seeds + 1, dtype=np.uint64), sample_every=1)
    tol = spec.shape_tol
    times, outcomes = [], []
    for i in range(seeds):
        left = bool(run.status[i] != 0)
        t = None if left else convergence_time(run.t, run.shape_error[i], tol)
        outcomes.append(
            "formed" if t is not None else classify(run.final_points[i], spec.formation, tol, False, left)[0]
        )
        if t is not None:
            times.append(t)
    arr = np.array(times)
    return {
        "seeds": seeds,
        "dt_s": spec.dt,
        "latency_steps": spec.delay_steps,
        "outcomes": dict(Counter(outcomes)),
        "convergence_time_s": (
            {"min": float(arr.min()), "p50": float(np.median(arr)), "max": float(arr.max())} if arr.size else None
        ),
    }


def crosscheck(
    scenario: str,
    points: list[tuple[float, float]],
    out: Path,
    seeds: int = 20,
    margin_s: float = 1.5,
    timeout_s: float = 60.0,
) -> dict[str, Any]:
    """Both sides at every (loss, latency) point, and whether they agree; writes ``out/results.json``."""
    if not fleet_command_available():
        raise ConfigError(scenario, ["triform fleet up is not available in this installation"])
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for loss, lat in points:
        twin = batch_twin(scenario, loss, lat, seeds, timeout_s)
        fleet = run_fleet(scenario, loss, lat, out / f"fleet-loss{loss:g}-latency{lat:g}", timeout_s)
        majority = Counter(twin["outcomes"]).most_common(1)[0][0]
        t_fleet = fleet.get("convergence_time_s")
        t_b = twin["convergence_time_s"]
        same_outcome = fleet.get("outcome") == majority
        in_range = (t_fleet is None and t_b is None) or (
            t_fleet is not None and t_b is not None and t_b["min"] - margin_s <= t_fleet <= t_b["max"] + margin_s
        )
        rows.append(
            {
                "loss": loss,
                "latency_s": lat,
                "batch": twin,
                "fleet": {
                    **{k: fleet.get(k) for k in ("outcome", "converged", "convergence_time_s", "final_shape_error",
                                                 "min_pair_distance", "stopped_because", "latency_s")},
                    "messages": (fleet.get("network") or {}).get("totals"),
                },
                "agree": bool(same_outcome and in_range),
            }
        )  # fmt: skip
    res = {
        "kind": "crosscheck",
        "experiment": {"scenario": scenario, "points": points, "seeds": seeds, "margin_s": margin_s,
                       "timeout_s": timeout_s, "robot": FLEET_ROBOT.model_dump(), "agent_hz": AGENT_HZ},
        "groups": rows,
        "figures": [],
    }  # fmt: skip
    write_json(out / "experiment.json", res["experiment"])
    write_json(out / "results.json", res)
    return res
