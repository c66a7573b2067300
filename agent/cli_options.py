"""Command-line options that several ``triform`` commands share, spelled (and documented) once."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

FleetOption = Annotated[str, typer.Option(metavar="FLEET", help="a fleet file, or the name of one in configs/fleets")]
ConnectOption = Annotated[
    list[str] | None,
    typer.Option(metavar="ENDPOINT", help="Zenoh endpoint to connect to (default: the fleet file's router)"),
]
ReportOption = Annotated[Path | None, typer.Option(metavar="PATH", help="write final counters (JSON) here on exit")]
SafetyOption = Annotated[
    bool,
    typer.Option(
        "--safety/--no-safety",
        help="the safety filter against every robot near (on unless the fleet file's safety.enabled is false); "
        "--no-safety runs the law alone",
    ),
]
RobotRouterOption = Annotated[
    list[str] | None,
    typer.Option(
        metavar="ROBOT=ENDPOINT",
        help="connect ROBOT's session to this endpoint (its own router) instead of --connect's",
    ),
]
ReportDirOption = Annotated[
    Path | None,
    typer.Option(metavar="DIR", help="write each robot's final counters (JSON) to DIR/ROLE-ROBOT.json on exit"),
]


def parse_robot_routers(
    values: list[str] | None, where: str = "--robot-router", flag: str = "--robot-router"
) -> dict[str, str]:
    """``NAME=ENDPOINT`` items as a mapping; :class:`ConfigError` for an item without ``=`` or a bad endpoint."""
    from agent.errors import ConfigError
    from agent.zconfig import check_endpoint

    out: dict[str, str] = {}
    problems = []
    for item in values or []:
        name, sep, endpoint = item.partition("=")
        try:
            if not sep or not name:
                raise ValueError(f"{item!r} is not NAME=ENDPOINT")
            out[name] = check_endpoint(endpoint)
        except ValueError as exc:
            problems.append(f"{flag}: {exc}")
    if problems:
        raise ConfigError(where, problems)
    return out


@dataclass(frozen=True)
class Hosted:
    """One robot's node in a process that may host several: where its session connects, where its report goes."""

    robot: str
    connect: list[str] | None
    """Endpoints (``None``: the fleet file's router)."""
    report: Path | None

    @property
    def endpoints(self) -> str:
        """Where its session connects, as one string (nodes of a process with the same may share a session)."""
        return "the fleet file's router" if self.connect is None else " ".join(self.connect)


def hosted_robots(
    role: str,
    robots: list[str],
    connect: list[str] | None = None,
    robot_router: list[str] | None = None,
    report: Path | None = None,
    report_dir: Path | None = None,
) -> list[Hosted]:
    """The robots one ``triform ROLE`` process hosts, from its options; :class:`ConfigError` naming what is wrong.

    ``--report FILE`` is for one robot; ``--report-dir DIR`` gives each robot ``DIR/ROLE-ROBOT.json``. A robot
    named in ``--robot-router`` connects there, every other one to ``--connect`` (or the fleet's router).
    """
    from agent.errors import ConfigError

    problems = []
    try:
        routers = parse_robot_routers(robot_router)
    except ConfigError as exc:
        routers, problems = {}, exc.problems
    if not robots:
        problems.append("--robot: name at least one robot")
    dup = sorted({r for r in robots if robots.count(r) > 1})
    if dup:
        problems.append(f"--robot: {', '.join(dup)} given more than once")
    if report is not None and len(robots) > 1:
        problems.append(f"--report: one file for {len(robots)} robots; use --report-dir")
    if report is not None and report_dir is not None:
        problems.append("--report and --report-dir: give one of them")
    stray = sorted(set(routers) - set(robots))
    if stray:
        problems.append(f"--robot-router: {', '.join(stray)} not among the robots of this process")
    if problems:
        raise ConfigError(f"triform {role}", problems)
    return [
        Hosted(
            r,
            [routers[r]] if r in routers else connect,
            report if report is not None else None if report_dir is None else report_dir / f"{role}-{r}.json",
        )
        for r in robots
    ]
