"""``triform dds-robots``: a fleet's TurtleBot3s played on DDS (one Cyclone DDS participant per robot).

Rehearse a deployment without robots: run this, then ``triform fleet up FLEET --robots dds`` (or the
deployed agents and bridges); the bridges cannot tell the stand-ins from stock TurtleBot3s on plain DDS.
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from agent.cli_options import FleetOption
from agent.files import write_json

if TYPE_CHECKING:
    from agent.fleetfile import Fleet
    from simfleet.standins.tb3 import StandInSpec


def stand_in_specs(fleet: Fleet, clock_offset_s: float = 0.0) -> list[StandInSpec]:
    """One stand-in per robot of ``fleet``: its namespace, domain, cmd_vel type, model, start pose, odometry drift and
    map pose (for a robot whose ``pose`` is a map source)."""
    from bridge.pose import pose_source
    from bridge.rosnames import ros_domain, ros_namespace
    from simfleet.standins.tb3 import StandInSpec

    specs = []
    for r in fleet.spec.robots:
        ns = ros_namespace(r.name, r.options)
        specs.append(
            StandInSpec(
                name=ns,
                domain_id=ros_domain(r.ros_domain_id, r.options),
                cmd_vel_type=r.cmd_vel_guess,
                model=r.model,
                start_pose=(float(r.start[0]), float(r.start[1]), float(r.start[2])),
                clock_offset_s=clock_offset_s,
                drift=fleet.drift(r.name),
                map_pose=pose_source(fleet.pose(r.name), ns),
            )
        )
    return specs


def run_dds_robots(fleet_name: str, loopback: bool, report: Path | None, clock_offset_s: float) -> None:
    from agent.fleetfile import load_fleet
    from bridge.ddsconfig import require_cyclonedds, use_loopback
    from simfleet.standins.dds import DdsFleet

    fleet = load_fleet(fleet_name)
    require_cyclonedds()
    if loopback:
        use_loopback()
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda signum, frame: stop.set())
    specs = stand_in_specs(fleet, clock_offset_s)
    with DdsFleet(specs) as robots:
        domains = sorted({s.domain_id for s in specs})
        typer.echo(f"{len(specs)} TurtleBot3 stand-ins on DDS domain(s) {', '.join(map(str, domains))}", err=True)
        started = time.monotonic()
        while not stop.wait(0.5):
            if robots.errors:
                typer.echo(f"stand-in error: {robots.errors[-1]}", err=True)
        out = {"role": "dds-robots", "robots": robots.report(), "wall_s": time.monotonic() - started}
    if report is not None:
        report.parent.mkdir(parents=True, exist_ok=True)
        write_json(report, out)


def register(app: typer.Typer) -> None:
    @app.command("dds-robots")
    def dds_robots(
        fleet: FleetOption,
        loopback: Annotated[
            bool, typer.Option(help="Cyclone DDS on the loopback interface only (one-machine rehearsals)")
        ] = False,
        clock_offset: Annotated[float, typer.Option(help="skew the stand-ins' clocks by this many seconds")] = 0.0,
        report: Annotated[Path | None, typer.Option(help="write final poses and command logs (JSON) here")] = None,
    ) -> None:
        """Play FLEET's TurtleBot3s on DDS like turtlebot3_node: rt/<ns>/cmd_vel in, rt/<ns>/odom out at 20 Hz,
        odometry from zero, the last command kept; until Ctrl-C."""
        run_dds_robots(fleet, loopback, report, clock_offset)
