"""One fleet in one process: the simulator, its summary and figures, and the paper's scenarios reproduced."""

from __future__ import annotations

from typing import TYPE_CHECKING

from agent.lazy import lazy_exports

if TYPE_CHECKING:
    from simfleet.sim.engine import SimResult, run_scenario, run_with_progress, summarize_run
    from simfleet.sim.plots import plot_formation, plot_trajectory
    from simfleet.sim.reproduce import run_all
    from simfleet.sim.summary import Summary, summarize, write_run_outputs

__all__ = [
    "SimResult",
    "Summary",
    "plot_formation",
    "plot_trajectory",
    "run_all",
    "run_scenario",
    "run_with_progress",
    "summarize",
    "summarize_run",
    "write_run_outputs",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "SimResult": "simfleet.sim.engine",
        "run_scenario": "simfleet.sim.engine",
        "run_with_progress": "simfleet.sim.engine",
        "summarize_run": "simfleet.sim.engine",
        "Summary": "simfleet.sim.summary",
        "summarize": "simfleet.sim.summary",
        "write_run_outputs": "simfleet.sim.summary",
        "plot_formation": "simfleet.sim.plots",
        "plot_trajectory": "simfleet.sim.plots",
        "run_all": "simfleet.sim.reproduce",
    },
)
