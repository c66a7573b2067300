"""``triform doctor`` and ``triform deploy render`` as a user runs them: real processes, their output, their
exit codes, and one ``error:`` line per problem on bad input (the doctor's diagnoses are in ``test_doctor.py``)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from agent import keys
from agent.fleetfile import load_fleet
from bridge.inventory import load_inventory, render
from simfleet.launch.processes import REPO_ROOT
from simfleet.standins.cli import stand_in_specs
from simfleet.standins.ros2dds import Ros2DdsFleet
from tests.loopback import client, free_port, must_happen, zenoh_session

EXAMPLE = REPO_ROOT / "deploy" / "inventory.example.yaml"


def triform(*args: str, cwd: Path = REPO_ROOT) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "COLUMNS": "200"}  # rich's tables at full width
    return subprocess.run(
        [sys.executable, "-m", "triform", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )


def test_deploy_render_writes_every_machines_files_and_says_what_next(tmp_path: Path) -> None:
    out = tmp_path / "out"
    r = triform("deploy", "render", str(EXAMPLE), "--out", str(out))
    assert r.returncode == 0, r.stderr
    inv, fleet = load_inventory(EXAMPLE)
    written = sorted(p for p in out.rglob("*") if p.is_file())
    robots = ", ".join(r.name for r in inv.robots)
    assert r.stdout.splitlines() == [
        f"wrote {len(written)} files under {out}/ (base/, {robots})",
        f"next: {out}/make-certs.sh, then copy each folder and its certificates (deploy/README.md)",
    ]
    same = tmp_path / "same"
    assert sorted(p.relative_to(same) for p in render(inv, fleet, same)) == [p.relative_to(out) for p in written]
    # the example's tb3_0 is ros2dds on the base: the one placement a lost base router cannot stop
    assert r.stderr.splitlines() == [
        "warning: tb3_0: ros2dds with runs: base keeps its last command if the base router or the network to it is "
        "lost; runs: robot (or the dds backend) stops it"
    ]


def test_deploy_render_of_a_bad_inventory_is_one_error_line_per_problem_and_exit_2(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.yaml"
    r = triform("deploy", "render", str(missing), "--out", str(tmp_path / "out"))
    assert (r.returncode, r.stderr.splitlines()) == (2, [f"error: {missing}: cannot read: No such file or directory"])
    data = yaml.safe_load(EXAMPLE.read_text())
    data["fleet"] = str(EXAMPLE.parent / data["fleet"])
    data["robots"][1]["distro"] = "hardy"
    data["robots"][2]["model"] = "tank"
    bad = tmp_path / "inv.yaml"
    bad.write_text(yaml.safe_dump(data))
    r = triform("deploy", "render", str(bad), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.splitlines() == [
        f"error: {bad}: robots[1].distro: Input should be 'humble' or 'jazzy'",
        f"error: {bad}: robots[2].model: Input should be 'burger' or 'waffle_pi'",
    ]
    assert not (tmp_path / "out").exists()  # nothing written


def test_the_doctor_refuses_an_unknown_robot_or_fleet_before_listening(tmp_path: Path) -> None:
    r = triform("doctor", "--fleet", "exp1-square-line", "--robot", "tb3_9")
    assert r.returncode == 2 and r.stdout == ""
    source = load_fleet("exp1-square-line").source
    assert r.stderr.splitlines() == [
        f"error: {source}: robots: no robot named 'tb3_9' (robots: tb3_0, tb3_1, tb3_2, tb3_3)"
    ]
    r = triform("doctor", "--fleet", str(tmp_path / "none.yaml"))
    assert r.returncode == 2 and [line[:7] for line in r.stderr.splitlines()] == ["error: "], r.stderr
    assert "none.yaml" in r.stderr
    r = triform("doctor", "--fleet", "exp1-square-line", "--duration", "0.1")  # typer's own check of the range
    assert r.returncode == 2 and "Invalid value for '--duration'" in r.stderr and "equal to 0.5" in r.stderr


@pytest.fixture
def ros2dds_lab(tmp_path: Path) -> Iterator[Path]:
    """A router; tb3_0 a ros2dds stand-in with its bridge's token held; tb3_1 silent. Yields the fleet file."""
    router = f"tcp/127.0.0.1:{free_port()}"
    base = load_fleet("exp1-square-line")
    data = base.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = base.formation.to_spec()
    data["zenoh"]["router"] = [router]
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    fleet = load_fleet(str(path))
    with (
        zenoh_session("router", listen=[router]),
        Ros2DdsFleet(stand_in_specs(fleet)[:1], router),
        client(router, "tb3_0's bridge") as bridge,
        client(router, "watcher") as watcher,
    ):
        bridge.token(keys.bridge_alive(fleet.name, "tb3_0"))
        alive: set[str] = set()
        watcher.watch_liveliness(keys.all_alive(fleet.name), lambda k, up: (alive.add if up else alive.discard)(k))
        must_happen(lambda: keys.bridge_alive(fleet.name, "tb3_0") in alive, what="the bridge's token at the router")
        yield path


@pytest.mark.multiprocess
def test_the_doctor_prints_a_row_per_robot_and_fails_for_a_silent_one(ros2dds_lab: Path) -> None:
    # tb3_0's verdict is left to test_doctor.py: on a loaded machine late odometry reads as clock skew
    r = triform("doctor", "--fleet", str(ros2dds_lab), "--robot", "tb3_0", "--robot", "tb3_1", "--duration", "2")
    assert r.returncode == 1, r.stdout + r.stderr
    rows = [[c.strip() for c in line.split("│")[1:-1]] for line in r.stdout.splitlines() if line.startswith("│")]
    # robot, backend, odometry, rate, clock skew, bridge, agent, verdict
    cells = {row[0]: row for row in rows if row and row[0]}
    assert sorted(cells) == ["tb3_0", "tb3_1"], r.stdout
    answers, silent = cells["tb3_0"], cells["tb3_1"]
    assert answers[1] == "ros2dds" and int(answers[2]) > 0 and answers[3].endswith(" Hz") and answers[5] == "running"
    assert silent[1:4] == ["ros2dds", "0", "-"] and silent[5:] == ["not running", "not running", "problem"]
    assert "tb3_1: nothing arrives on the Zenoh key tb3_1/odom" in r.stdout
    assert "tb3_2" not in r.stdout and r.stderr == ""
