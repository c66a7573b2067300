"""Figures of experiment folders, from group summaries made the way the experiments make them: outcome bars,
convergence curves, loss x latency heatmaps and growth with N; edge cases (no success, a missing cell) included."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from simfleet.batch.engine import BatchSpec
from simfleet.experiments.groups import TrialRecord, summarize_group
from simfleet.experiments.plots import plot_convergence, plot_large, plot_outcomes, plot_sweep
from simfleet.experiments.runs import large_formation, load_named_formation
from simfleet.world.scenario import Outcome
from tests.figures import assert_png

DPI = 110
SQUARE = BatchSpec(formation=load_named_formation("square"), duration=10.0)


def trial(group: str, n: int, outcome: Outcome, t: float | None) -> TrialRecord:
    """One finished trial of ``group``; formed (and converged at ``t`` s) when ``outcome == "formed"``."""
    formed = outcome == "formed"
    return TrialRecord(
        group=group, trial=n, seed=n, scenario="square", method="proposed", robot_model="waffle_pi", start="random",
        outcome=outcome, success=formed, converged=formed, convergence_time_s=t if formed else None,
        final_shape_error=0.001 if formed else 0.5, max_distance_error=0.01, max_area_error=0.01,
        min_pair_distance=0.3, collided=False, reflected=outcome == "reflected", stuck=outcome == "not_formed",
        left_domain=outcome == "left_domain", status="ok", left_at_s=None, substeps=1, relabelings=0,
        final_speed=0.0, duration_s=10.0, final_positions=[[0.0, 0.0]] * 4, wall_s=0.01, cpu_s=0.01,
    )  # fmt: skip


def mixed(group: str) -> list[TrialRecord]:
    """Twelve trials: eight formed between 2 and 9 s, one of every failure."""
    formed = [trial(group, i, "formed", 2.0 + i) for i in range(8)]
    failed: list[Outcome] = ["reflected", "folded", "not_formed", "left_domain"]
    return formed + [trial(group, 8 + i, o, None) for i, o in enumerate(failed)]


def none_formed(group: str) -> list[TrialRecord]:
    return [trial(group, i, "not_formed", None) for i in range(5)]


def test_outcome_bars_with_a_group_that_never_formed(tmp_path: Path) -> None:
    groups = {
        "proposed/random": summarize_group(mixed("a"), SQUARE),
        "edges/line": summarize_group(none_formed("b"), SQUARE),
    }
    out = plot_outcomes(groups, "outcomes", tmp_path / "new" / "outcomes.png")
    assert out == tmp_path / "new" / "outcomes.png"
    assert_png(out, (max(4.5, 1.3 * 2 + 2.5), 4.2), DPI)  # the figure widens with the number of groups


def test_convergence_curves_empty_ones_included(tmp_path: Path) -> None:
    records = {"proposed": mixed("proposed"), "never": none_formed("never"), "no trials": []}
    assert_png(plot_convergence(records, 10.0, "convergence", tmp_path / "convergence.png"), (10.0, 4.0), DPI)
    nothing = {"never": none_formed("never")}  # no curve has a point: the time axis is the run's duration
    assert_png(plot_convergence(nothing, 10.0, "none formed", tmp_path / "nothing.png"), (10.0, 4.0), DPI)


def sweep_cells() -> list[dict[str, Any]]:
    """Two methods over loss x latency, as ``sweep`` writes them; one cell of the grid never ran, one never formed."""
    cells = []
    for method in ("proposed", "edges"):
        for lat in (0.0, 0.05):
            for loss in (0.0, 0.2, 0.5):
                if method == "edges" and (loss, lat) == (0.5, 0.05):
                    continue
                recs = none_formed("x") if loss == 0.5 else mixed("x")
                cells.append(
                    {"method": method, "loss": loss, "latency_s": lat, "summary": summarize_group(recs, SQUARE)}
                )
    return cells


def test_sweep_heatmaps_of_success_and_of_time_with_gaps(tmp_path: Path) -> None:
    cells = sweep_cells()
    assert all(c["summary"]["convergence_time_s"] is None for c in cells if c["loss"] == 0.5)  # no time to show
    for key in ("success", "convergence_time_s"):
        out = plot_sweep(cells, key, key, f"sweep of {key}", tmp_path / f"sweep_{key}.png")
        assert_png(out, (4.6 * 2 + 0.8, 4.0), DPI)
    one = [c for c in cells if c["method"] == "proposed"]
    assert_png(plot_sweep(one, "success", "success rate", "one method", tmp_path / "one.png"), (4.6 + 0.8, 4.0), DPI)


def test_growth_with_the_number_of_agents_with_a_size_that_never_formed(tmp_path: Path) -> None:
    cells = []
    for shape in ("grid", "disk"):
        for n in (10, 25):
            spec = BatchSpec(formation=large_formation(shape, n), duration=10.0)
            recs = none_formed("x") if (shape, n) == ("disk", 25) else mixed("x")
            cells.append({"shape": shape, "agents": n, "summary": summarize_group(recs, spec)})
    assert_png(plot_large(cells, "large formations", tmp_path / "large.png"), (14.0, 4.0), DPI)
    assert_png(plot_large(cells[:1], "one size", tmp_path / "one.png"), (14.0, 4.0), DPI)
