"""``triform formation tune``: candidates keep the shape; the search writes a valid file with its table."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agent.defaults import configs_dir
from agent.formation import load_formation
from simfleet.experiments.tune import (
    EDGE_CHOICES,
    TRIPLET_CHOICES,
    Setup,
    candidate,
    evaluate,
    given,
    tune,
    write_tuned,
)
from simfleet.world.scenario import RobotSpec

HEXAGON = configs_dir() / "formations" / "hexagon.yaml"


@pytest.mark.parametrize("triplets", TRIPLET_CHOICES)
@pytest.mark.parametrize("edges", EDGE_CHOICES)
def test_every_candidate_asks_for_the_same_shape(triplets: str, edges: str) -> None:
    base = load_formation(HEXAGON)
    c = candidate(base, triplets, edges, 2.0)
    assert c is not None
    f = c.formation
    np.testing.assert_allclose(f.targets, base.targets - base.targets.mean(axis=0), atol=1e-9)
    d = np.hypot(*(f.targets[f.edges[:, 0]] - f.targets[f.edges[:, 1]]).T)
    np.testing.assert_allclose(f.edge_distance, d, atol=1e-9)
    sides = {tuple(sorted((int(t[a]), int(t[(a + 1) % 3])))) for t in f.triplets for a in range(3)}
    assert sides <= {tuple(e) for e in np.sort(f.edges, axis=1).tolist()}
    if edges == "all":
        assert len(f.edges) == 15
    np.testing.assert_allclose(f.tri_gain, base.tri_gain.mean() * 2.0)


def test_evaluate_counts_successes_within_the_time_bound() -> None:
    base = load_formation(HEXAGON)
    short = evaluate(given(base), Setup(RobotSpec(), time_bound_s=0.05), trials=20, seed=1)
    enough = evaluate(given(base), Setup(RobotSpec(), time_bound_s=20.0), trials=20, seed=1)
    assert short.n == enough.n == 20
    assert short.success == 0 < enough.success


def test_tune_writes_a_formation_file_headed_by_its_before_and_after_table(tmp_path: Path) -> None:
    out = tmp_path / "tuned.yaml"
    cmd = [sys.executable, "-m", "triform", "formation", "tune", str(HEXAGON), "--out", str(out)]
    r = subprocess.run(
        [*cmd, "--trials", "20", "--final-trials", "40", "--time-bound", "10", "--gains", "2"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    head = [line for line in out.read_text().splitlines() if line.startswith("#")]
    assert any(line.startswith("#   before: triplets given") for line in head)
    assert any("success" in line and "of 40" in line for line in head)
    tuned = load_formation(out)
    base = load_formation(HEXAGON)
    np.testing.assert_allclose(tuned.targets, base.targets - base.targets.mean(axis=0), atol=1e-6)


def test_tune_refuses_a_broken_file_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nagents: 2\n")
    r = subprocess.run(
        [sys.executable, "-m", "triform", "formation", "tune", str(bad), "--out", str(tmp_path / "o.yaml")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().startswith(f"error: {bad}: agents")


def test_a_tune_with_bodies_starts_them_apart_keeps_them_apart_and_says_so(tmp_path: Path) -> None:
    burger = RobotSpec(model="unicycle", v_max=0.22, w_max=2.84, turtlebot3="burger")
    setup = Setup(burger, time_bound_s=2.0)
    res = tune(load_formation(HEXAGON), setup, trials=10, final_trials=10, gain_scales=[2.0])
    assert res.before_final.overlaps == res.after_final.overlaps == 0  # footprints, not delta
    out = tmp_path / "tuned.yaml"
    write_tuned(res, out, "triform formation tune ...", setup)
    head = out.read_text().splitlines()[1]
    assert head.startswith("# success = formed within 2 s from random starts (unicycle, burger footprint 0.135 m")
