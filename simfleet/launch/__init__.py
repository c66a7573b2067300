"""A live fleet as OS processes: starting and supervising them, watching the fleet, and ``triform fleet up``."""

from __future__ import annotations

from typing import TYPE_CHECKING

from agent.lazy import lazy_exports

if TYPE_CHECKING:
    from simfleet.launch.fleet import FleetRun, RunOptions, RunResult
    from simfleet.launch.monitor import Monitor
    from simfleet.launch.processes import ProcessFleet

__all__ = ["FleetRun", "Monitor", "ProcessFleet", "RunOptions", "RunResult"]

__getattr__ = lazy_exports(
    __name__,
    {
        "FleetRun": "simfleet.launch.fleet",
        "RunOptions": "simfleet.launch.fleet",
        "RunResult": "simfleet.launch.fleet",
        "ProcessFleet": "simfleet.launch.processes",
        "Monitor": "simfleet.launch.monitor",
    },
)
