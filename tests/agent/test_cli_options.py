"""The options every process hosting robots shares: which robots, where each connects, where each reports."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent.cli_options import Hosted, hosted_robots
from agent.errors import ConfigError


def test_each_robot_gets_its_own_router_or_the_common_endpoint_and_its_own_report() -> None:
    got = hosted_robots(
        "bridge", ["a", "b"], ["tcp/127.0.0.1:7447"], ["b=tcp/127.0.0.1:9000"], report_dir=Path("reports")
    )
    assert got == [
        Hosted("a", ["tcp/127.0.0.1:7447"], Path("reports/bridge-a.json")),
        Hosted("b", ["tcp/127.0.0.1:9000"], Path("reports/bridge-b.json")),
    ]
    assert hosted_robots("agent", ["a"], None, None, Path("a.json")) == [Hosted("a", None, Path("a.json"))]


def test_options_that_cannot_be_meant_are_refused_each_named() -> None:
    with pytest.raises(ConfigError) as err:
        hosted_robots("agent", ["a", "b", "a"], None, ["c=tcp/127.0.0.1:9000", "b"], Path("x.json"), Path("d"))
    text = str(err.value)
    for part in (
        "a given more than once",
        "one file for 3 robots; use --report-dir",
        "give one of them",
        "'b' is not NAME=ENDPOINT",
    ):
        assert part in text
    with pytest.raises(ConfigError, match="c not among the robots of this process"):
        hosted_robots("guard", ["a"], None, ["c=tcp/127.0.0.1:9000"])
