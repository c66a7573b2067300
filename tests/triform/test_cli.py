"""The ``triform`` command as a user runs it: real subprocesses, exit codes, files written."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def triform(*args: str, optimize: bool = False, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, *(["-O"] if optimize else []), "-m", "triform", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=240, cwd=cwd)


@pytest.mark.parametrize("optimize", [False, True])
def test_a_broken_formation_file_gives_one_line_per_problem_and_exit_2(tmp_path: Path, optimize: bool) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nagents: 4\nedges:\n  - {pair: [0, 9], k: 0.5}\n  - {pair: [1, 2], k: -1}\ntriplets: []\n")
    r = triform("formation", "check", str(bad), optimize=optimize)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines == [f"error: {bad}: edges[1].k: Input should be greater than or equal to 0.000001"]
    bad.write_text("name: x\nagents: 4\nedges:\n  - {pair: [0, 9], k: 0.5}\ntriplets: []\n")
    lines = triform("formation", "check", str(bad), optimize=optimize).stderr.strip().splitlines()
    assert lines == [f"error: {bad}: edges[0].pair: agent 9 is not one of 0..3"]


def test_formation_check_and_show(tmp_path: Path) -> None:
    r = triform("formation", "check", str(ROOT / "configs" / "formations" / "hexagon.yaml"))
    assert r.returncode == 0, r.stderr
    assert "edge 3-5: k = 0.4764, distance = 0.8000 m" in r.stdout
    png = tmp_path / "hex.png"
    r = triform("formation", "show", str(ROOT / "configs" / "formations" / "hexagon.yaml"), "--out", str(png))
    assert r.returncode == 0 and png.read_bytes()[:4] == b"\x89PNG"


def test_sim_writes_the_summary_contract(tmp_path: Path) -> None:
    r = triform("sim", "fig8-square-line", "--out", str(tmp_path), "--no-progress")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    keys = {
        "scenario",
        "method",
        "robot_model",
        "converged",
        "convergence_time_s",
        "final_shape_error",
        "max_distance_error",
        "max_area_error",
        "min_pair_distance",
        "final_positions",
        "duration_s",
    }
    assert keys <= set(s)
    assert s["converged"] is True and s["robot_model"] == "unicycle" and len(s["final_positions"]) == 4
    import numpy as np

    npz = np.load(tmp_path / "trajectory.npz")
    assert npz["points"].shape == (3001, 4, 2)
    assert (tmp_path / "trajectory.png").read_bytes()[:4] == b"\x89PNG"


def test_unknown_scenario_and_bad_option_fail_cleanly(tmp_path: Path) -> None:
    r = triform("sim", "no-such-scenario")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "no-such-scenario" in r.stderr
    r = triform("sim", "fig8-square-line", "--method", "magic")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "magic" in r.stderr


def test_a_start_inside_delta_is_refused(tmp_path: Path) -> None:
    sc = tmp_path / "s.yaml"
    sc.write_text("name: s\nformation: square\nstart: {positions: [[0, 0], [0.1, 0], [1, 1], [0, 1]]}\n")
    r = triform("sim", str(sc))
    assert r.returncode == 2 and "outside the law's domain" in r.stderr and "Traceback" not in r.stderr


def _tree(cmd: object) -> object:
    """A click command as (name, callback, subcommands) all the way down: what a user can run and what it runs."""
    cb = getattr(cmd, "callback", None)
    where = None if cb is None else f"{cb.__module__}.{cb.__qualname__}"
    subs = getattr(cmd, "commands", {})
    return (where, {name: _tree(sub) for name, sub in sorted(subs.items())})


def test_each_command_is_built_whole_from_its_own_registrars_alone() -> None:
    import typer

    from triform.cli import OWNERS, _register, command_of

    full = typer.Typer()
    _register(full)
    everything = typer.main.get_command(full).commands  # type: ignore[attr-defined]
    assert set(OWNERS) == set(everything), "a top-level command without its registrars in triform.cli.OWNERS"
    for name, owners in OWNERS.items():
        alone = typer.Typer()
        _register(alone, only=owners)
        built = typer.main.get_command(alone)
        got = built.commands[name] if hasattr(built, "commands") else built  # one command: typer returns it bare
        assert _tree(got) == _tree(everything[name]), name
    assert command_of(["fleet", "up", "--loss", "0.2"]) == "fleet" and command_of(["--help"]) is None


def test_a_robots_agent_command_imports_neither_the_simulator_nor_the_bridge() -> None:
    script = (
        "import sys\n"
        "sys.argv = ['triform', 'agent', '--help']\n"
        "from triform.cli import main\n"
        "try:\n"
        "    main()\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(sorted(m for m in sys.modules if m.startswith(('simfleet.', 'bridge.')) and m != 'simfleet.cli'))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"
