"""Issue 10: a non-UTF-8 file (6 commands had a traceback), YAML nested 100,000 deep (10 commands) and a FIFO
given as a file (hung) are each refused by every command that reads a file, with ``error:`` lines and exit 2.

The real ``triform`` entry point runs every command in one child process, one after another, each under an
alarm so that a hang is a failure of that command and not of the run.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from simfleet.launch.processes import REPO_ROOT, child_env

COMMANDS = [
    ["formation", "check", "FILE"],
    ["formation", "show", "FILE", "--out", "OUT/f.png"],
    ["formation", "tune", "FILE", "--out", "OUT/tune"],
    ["sim", "FILE", "--out", "OUT/sim", "--no-progress"],
    ["fleet", "up", "FILE", "--out", "OUT/fleet", "--no-progress"],
    ["agent", "--fleet", "FILE", "--robot", "tb3_0"],
    ["bridge", "--fleet", "FILE", "--robot", "tb3_0"],
    ["guard", "--fleet", "FILE", "--robot", "tb3_0"],
    ["router", "--fleet", "FILE"],
    ["router", "--config", "FILE"],
    ["simfleet", "--fleet", "FILE"],
    ["doctor", "--fleet", "FILE"],
    ["deploy", "render", "FILE", "--out", "OUT/deploy"],
]
SECONDS_PER_COMMAND = 30

DRIVER = r"""
import contextlib, io, json, signal, sys, time
import triform.cli
from triform.cli import main

triform.cli._register()
triform.cli._register = lambda *a, **k: None  # main() registers the commands on each call; once is what a process does

def on_alarm(signum, frame):
    raise TimeoutError("still running after the alarm")

signal.signal(signal.SIGALRM, on_alarm)
seconds = int(sys.argv[2])
for argv in json.loads(sys.argv[1]):
    err, code, start = io.StringIO(), None, time.monotonic()
    sys.argv = ["triform", *argv]
    signal.alarm(seconds)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            main()
        code = 0
    except SystemExit as exc:
        code = exc.code
    except BaseException as exc:
        code = repr(exc)
    finally:
        signal.alarm(0)
    res = {"argv": argv, "code": code, "stderr": err.getvalue(), "s": time.monotonic() - start}
    print(json.dumps(res), flush=True)
"""
"""Runs each command line of ``argv[1]`` through ``triform``'s ``main``; one JSON line per command, at once, so
that a crash of the interpreter names the command that caused it."""


def hostile_files(root: Path) -> dict[str, Path]:
    root.mkdir(parents=True, exist_ok=True)
    non_utf8 = root / "latin1.yaml"
    non_utf8.write_bytes(b"name: caf\xe9\nagents: 4\n")
    deep = root / "deep.yaml"
    deep.write_text("[" * 100_000 + "]" * 100_000 + "\n")
    fifo = root / "fifo.yaml"
    os.mkfifo(fifo)
    return {"non-UTF-8": non_utf8, "nested 100,000 deep": deep, "a FIFO": fifo}


@pytest.mark.timeout(900)
def test_every_command_that_reads_a_file_refuses_a_hostile_one_in_error_lines(tmp_path: Path) -> None:
    files = hostile_files(tmp_path / "in")
    runs = [
        (what, [str(path) if a == "FILE" else a.replace("OUT", str(tmp_path / "out")) for a in cmd])
        for what, path in files.items()
        for cmd in COMMANDS
    ]
    results = run_commands([argv for _, argv in runs])
    bad = []
    for (what, argv), res in zip(runs, results, strict=True):
        lines = res["stderr"].strip().splitlines()
        path = next(a for a in argv if a.startswith(str(tmp_path / "in")))
        ok = res["code"] == 2 and lines and all(line.startswith("error: ") for line in lines)
        if not (ok and any(path in line for line in lines)):
            bad.append(f"{what}: triform {' '.join(argv)} -> {res['code']!r}: {res['stderr'][-300:]!r}")
    assert not bad, "\n".join(bad)


def run_commands(argvs: list[list[str]]) -> list[dict[str, Any]]:
    """Each command line through ``triform``'s ``main`` in one child (see :data:`DRIVER`); a crash fails."""
    r = subprocess.run(
        [sys.executable, "-c", DRIVER, json.dumps(argvs), str(SECONDS_PER_COMMAND)],
        capture_output=True,
        text=True,
        timeout=len(argvs) * SECONDS_PER_COMMAND + 60,
        cwd=REPO_ROOT,
        env=child_env(),
    )
    results = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    crashed = argvs[len(results)] if len(results) < len(argvs) else None
    assert r.returncode == 0 and crashed is None, f"exit {r.returncode} in triform {crashed}: {r.stderr[-2000:]}"
    return results


def test_implausible_values_are_error_lines_not_hangs_or_tracebacks(tmp_path: Path) -> None:
    """Issue 10: ``sim`` with ``dt: 1e-9`` or ``duration: 1e9`` tried to allocate 894 GiB / 8.7 TiB,
    ``duration: .inf`` and ``L: 1e-300`` hung, 10,000 agents, a start at 1e308 reported "a connected pair
    reached delta" and wrote ``Infinity``, and ``timeouts.command_s: .inf`` was accepted."""
    import yaml

    scenario = yaml.safe_load((REPO_ROOT / "configs/scenarios/exp1-square-line.yaml").read_text())
    scenario["formation"] = str(REPO_ROOT / "configs/formations/square.yaml")
    fleet = yaml.safe_load((REPO_ROOT / "configs/fleets/exp1-square-line.yaml").read_text())
    fleet["formation"] = str(REPO_ROOT / "configs/formations/square.yaml")
    n = 10_000
    grid = [[float(i % 100), float(i // 100)] for i in range(n)]
    cases: list[tuple[str, dict[str, object], dict[str, object], str]] = [
        ("sim", scenario, {"dt": 1e-9}, "dt: Input should be greater than or equal to 0.0001"),
        ("sim", scenario, {"duration": 1e9}, "duration: Input should be less than or equal to 86400"),
        ("sim", scenario, {"duration": float("inf")}, "duration: Input should be a finite number"),
        ("sim", scenario, {"robot": {"model": "unicycle", "L": 1e-300}}, "robot.L: Input should be greater than"),
        ("sim", scenario, {"start": {"positions": [[1e308, 0], [1, 0], [0, 1], [1, 1]]}}, "start.positions[0][0]"),
        ("sim", scenario, {"formation": {"agents": n, "targets": grid}, "start": {"random": {}}}, "equal to 1000"),
        ("fleet", fleet, {"timeouts": {"command_s": float("inf")}}, "timeouts.command_s: Input should be a finite"),
    ]
    argvs, wants = [], []
    for i, (kind, base, change, want) in enumerate(cases):
        path = tmp_path / f"{kind}-{i}.yaml"
        path.write_text(yaml.safe_dump({**base, **change}))
        if kind == "sim":
            argvs.append(["sim", str(path), "--out", str(tmp_path / f"out-{i}"), "--no-progress"])
            wants.append(want)
        else:
            argvs += [
                ["fleet", "up", str(path), "--out", str(tmp_path / f"out-{i}"), "--no-progress"],
                ["bridge", "--fleet", str(path), "--robot", "tb3_0"],
            ]
            wants += [want, want]
    bad = []
    for argv, want, res in zip(argvs, wants, run_commands(argvs), strict=True):
        lines = str(res["stderr"]).strip().splitlines()
        ok = res["code"] == 2 and lines and all(line.startswith("error: ") for line in lines)
        if not (ok and any(want in line for line in lines)):
            bad.append(f"triform {' '.join(argv)} -> {res['code']!r}: {str(res['stderr'])[-300:]!r}")
    assert not bad, "\n".join(bad)
