"""TurtleBot3 stand-ins on the real protocols (DDS, rmw_zenoh, zenoh-bridge-ros2dds), for rehearsing without robots."""

from __future__ import annotations

from typing import TYPE_CHECKING

from agent.lazy import lazy_exports

if TYPE_CHECKING:
    from simfleet.standins.dds import DdsFleet
    from simfleet.standins.rmw_zenoh import RmwZenohFleet
    from simfleet.standins.ros2dds import Ros2DdsFleet
    from simfleet.standins.tb3 import StandInFleet, StandInSpec, Tb3StandIn

__all__ = ["DdsFleet", "RmwZenohFleet", "Ros2DdsFleet", "StandInFleet", "StandInSpec", "Tb3StandIn"]

__getattr__ = lazy_exports(
    __name__,
    {
        "Tb3StandIn": "simfleet.standins.tb3",
        "StandInSpec": "simfleet.standins.tb3",
        "StandInFleet": "simfleet.standins.tb3",
        "DdsFleet": "simfleet.standins.dds",
        "RmwZenohFleet": "simfleet.standins.rmw_zenoh",
        "Ros2DdsFleet": "simfleet.standins.ros2dds",
    },
)
