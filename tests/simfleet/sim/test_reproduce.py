"""``triform reproduce``: the paper's outcomes for the proposed method, and the report."""

from __future__ import annotations

from pathlib import Path

import pytest

from simfleet.sim.reproduce import NO_RELABEL, WITH_FILTER, paper_scenarios, report_markdown, run_all, variants


def test_the_published_law_runs_alone_and_the_filter_beside_it() -> None:
    for sc in paper_scenarios():
        vs = dict(variants(sc))
        assert all(not v.safety.enabled for name, v in vs.items() if name != WITH_FILTER)
        assert vs[WITH_FILTER].safety.enabled and vs[WITH_FILTER].method == "proposed"
        assert WITH_FILTER not in dict(variants(sc, safety=False))


PAPER = {sc.name: sc for sc in paper_scenarios()}


def test_the_report_covers_all_eight_paper_scenarios() -> None:
    assert len(PAPER) == 8


# One test per scenario so parallel workers share the work.
@pytest.mark.parametrize("safety", [False, pytest.param(True, marks=[pytest.mark.slow, pytest.mark.timeout(1800)])])
@pytest.mark.parametrize("name", sorted(PAPER))
def test_every_paper_scenario_is_formed_by_the_proposed_method_and_reported(
    tmp_path: Path, safety: bool, name: str
) -> None:
    rows = run_all(tmp_path, show_progress=False, safety=safety, scenarios=[PAPER[name]])
    assert {r.scenario.name for r in rows} == {name}
    for r in rows:
        if r.variant == "proposed":
            assert r.summary.outcome == "formed", r.scenario.name
            assert r.summary.max_distance_error < 0.01 and r.summary.max_area_error < 0.01
        if r.variant == WITH_FILTER:
            assert r.summary.outcome == "formed", r.scenario.name
            assert r.summary.min_clearance_margin_m is not None and r.summary.min_clearance_margin_m >= 0.0
            assert r.summary.footprint_overlaps == 0 and r.paper is None
        else:
            assert not r.summary.safety_enabled
        if r.variant == NO_RELABEL:
            assert r.summary.outcome in ("not_formed", "folded"), r.scenario.name
        assert r.figure.is_file()
    if "line" in name or "diagonal" in name:
        assert all(r.summary.outcome == "not_formed" for r in rows if r.variant not in ("proposed", WITH_FILTER))
    assert sum(r.variant == WITH_FILTER for r in rows) == (1 if safety else 0)
    text = report_markdown(rows, tmp_path)
    assert "## Where this disagrees with the paper" in text
    assert text.count("![") == len(rows)
    for r in rows:
        if r.agrees is False:
            assert f"**{r.scenario.name}, {r.variant}**" in text
