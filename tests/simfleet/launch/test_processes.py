"""Process groups: started as ``python -m triform``, logged, and ended whatever happens."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import pytest

from simfleet.launch.processes import ProcessFleet, free_ports
from tests.loopback import must_happen


def test_a_process_that_ignores_sigterm_leaves_its_stacks_in_its_log_and_is_killed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ready = tmp_path / "ready"
    code = (
        "import faulthandler, pathlib, signal, time; faulthandler.register(signal.SIGUSR1); "
        f"signal.signal(signal.SIGTERM, signal.SIG_IGN); pathlib.Path({str(ready)!r}).touch(); time.sleep(60)"
    )
    stubborn = tmp_path / "stubborn"
    stubborn.write_text(f'#!/bin/sh\nexec {sys.executable} -c "{code}"\n')
    stubborn.chmod(0o755)
    monkeypatch.setattr(sys, "executable", str(stubborn))
    with ProcessFleet(tmp_path / "logs", grace_s=1.0) as procs:
        p = procs.start("stuck", "agent", ["agent"])
        must_happen(ready.exists, 30.0, "the child ready")
        procs.stop(["stuck"])
        assert p.returncode == -signal.SIGKILL
    log = p.log.read_text()
    assert "still running 1 s after SIGTERM" in log
    assert 'File "<string>", line 1' in log


def test_free_ports_are_distinct_and_bindable() -> None:
    import socket

    ports = free_ports(300)
    assert len(set(ports)) == 300  # one free_port after another once gave two robot routers the same port
    with socket.socket() as s:
        s.bind(("127.0.0.1", ports[-1]))
