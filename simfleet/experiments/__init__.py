"""Experiments at scale on the batch simulator: Monte-Carlo, sweeps, large formations, cross-check, replay, report."""

from __future__ import annotations

from typing import TYPE_CHECKING

from agent.lazy import lazy_exports

if TYPE_CHECKING:
    from simfleet.experiments.crosscheck import crosscheck
    from simfleet.experiments.groups import Group, TrialRecord, run_groups
    from simfleet.experiments.replay import replay
    from simfleet.experiments.report import write_report
    from simfleet.experiments.runs import large, montecarlo, sweep

__all__ = ["Group", "TrialRecord", "crosscheck", "large", "montecarlo", "replay", "run_groups", "sweep", "write_report"]

__getattr__ = lazy_exports(
    __name__,
    {
        "montecarlo": "simfleet.experiments.runs",
        "sweep": "simfleet.experiments.runs",
        "large": "simfleet.experiments.runs",
        "Group": "simfleet.experiments.groups",
        "TrialRecord": "simfleet.experiments.groups",
        "run_groups": "simfleet.experiments.groups",
        "crosscheck": "simfleet.experiments.crosscheck",
        "replay": "simfleet.experiments.replay",
        "write_report": "simfleet.experiments.report",
    },
)
