"""The stop signal of every triform process: SIGTERM stops it, and a shutdown that hangs still ends with its stacks."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from simfleet.launch.processes import REPO_ROOT
from tests.loopback import must_happen

CHILD = """
import pathlib, sys, time
import agent.runtime_cli as rc
rc.EXIT_GRACE_S = 0.5
stop = rc.stop_on_signals()
pathlib.Path(sys.argv[1]).touch()
stop.wait(30)
print("stopping", flush=True)
if sys.argv[2] == "hang":
    time.sleep(30)
"""


def run_child(tmp_path: Path, mode: str) -> subprocess.CompletedProcess[str]:
    ready = tmp_path / "ready"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(ready), mode],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        must_happen(ready.exists, 30.0, "the child ready")
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out)


def test_sigterm_sets_the_stop_event_and_a_clean_shutdown_exits_0(tmp_path: Path) -> None:
    res = run_child(tmp_path, "clean")
    assert res.returncode == 0, res.stdout
    assert "stopping" in res.stdout
    assert "Thread" not in res.stdout


def test_a_shutdown_that_hangs_prints_every_threads_stack_and_exits_1(tmp_path: Path) -> None:
    res = run_child(tmp_path, "hang")
    assert res.returncode == 1, res.stdout
    assert "stopping" in res.stdout
    assert "Timeout (0:00:00.500000)!" in res.stdout
    assert 'File "<string>", line 10 in <module>' in res.stdout
