"""The simulated world: scenario files and starts, simulated TurtleBot3s, the network emulator, the bag recorder."""

from __future__ import annotations

from typing import TYPE_CHECKING

from agent.lazy import lazy_exports

if TYPE_CHECKING:
    from simfleet.world.network import NetworkEmulator
    from simfleet.world.recorder import Recorder, bag_counts
    from simfleet.world.robots import SimFleetRobots, SimRobot
    from simfleet.world.scenario import Scenario, build_scenario, load_scenario
    from simfleet.world.starts import shape_targets, start_poses, trial_seeds

__all__ = [
    "NetworkEmulator",
    "Recorder",
    "Scenario",
    "SimFleetRobots",
    "SimRobot",
    "bag_counts",
    "build_scenario",
    "load_scenario",
    "shape_targets",
    "start_poses",
    "trial_seeds",
]

__getattr__ = lazy_exports(
    __name__,
    {
        "Scenario": "simfleet.world.scenario",
        "load_scenario": "simfleet.world.scenario",
        "build_scenario": "simfleet.world.scenario",
        "start_poses": "simfleet.world.starts",
        "shape_targets": "simfleet.world.starts",
        "trial_seeds": "simfleet.world.starts",
        "SimFleetRobots": "simfleet.world.robots",
        "SimRobot": "simfleet.world.robots",
        "NetworkEmulator": "simfleet.world.network",
        "Recorder": "simfleet.world.recorder",
        "bag_counts": "simfleet.world.recorder",
    },
)
