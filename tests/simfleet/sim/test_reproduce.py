"""``triform reproduce``: the paper's outcomes for the proposed method, and the report."""

from __future__ import annotations

from pathlib import Path

from simfleet.sim.reproduce import NO_RELABEL, report_markdown, run_all


def test_every_paper_scenario_is_formed_by_the_proposed_method_and_reported(tmp_path: Path) -> None:
    rows = run_all(tmp_path, show_progress=False)
    names = {r.scenario.name for r in rows}
    assert len(names) == 8
    for r in rows:
        if r.variant == "proposed":
            assert r.summary.outcome == "formed", r.scenario.name
            assert r.summary.max_distance_error < 0.01 and r.summary.max_area_error < 0.01
        if r.variant == NO_RELABEL:
            assert r.summary.outcome in ("not_formed", "folded"), r.scenario.name
        assert r.figure.is_file()
    lines = [r for r in rows if "line" in r.scenario.name or "diagonal" in r.scenario.name]
    assert all(r.summary.outcome == "not_formed" for r in lines if r.variant != "proposed")
    text = report_markdown(rows, tmp_path)
    assert "## Where this disagrees with the paper" in text
    assert text.count("![") == len(rows)
    for r in rows:
        if r.agrees is False:
            assert f"**{r.scenario.name}, {r.variant}**" in text
