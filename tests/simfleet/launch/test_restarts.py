"""``ProcessFleet.supervise``: real processes restarted after a death, as systemd's ``Restart=on-failure`` with a
start limit, and the run ended once the limit is hit."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from simfleet.errors import FleetError
from simfleet.launch.processes import ProcessFleet, RestartPolicy, free_port
from tests.loopback import must_happen

pytestmark = [pytest.mark.multiprocess, pytest.mark.timeout(180)]


def test_a_killed_process_is_restarted_and_counted(tmp_path: Path) -> None:
    with ProcessFleet(tmp_path, restart=RestartPolicy(max_restarts=5, interval_s=60.0)) as procs:
        p = procs.start("router", "router", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"])
        assert procs.supervise() == []
        first = p.pid
        os.killpg(first or 0, signal.SIGKILL)
        must_happen(lambda: procs.supervise() == ["router"], 30.0)
        assert p.running and p.pid != first and p.starts == 2
        assert procs.restarts() == {"router": 1}
        assert "--- exited with code -9: restart 1" in p.log.read_text()


def test_a_process_that_keeps_failing_hits_the_start_limit(tmp_path: Path) -> None:
    with ProcessFleet(tmp_path, restart=RestartPolicy(max_restarts=2, interval_s=60.0)) as procs:
        p = procs.start("agent", "agent", ["agent", "--fleet", str(tmp_path / "missing.yaml"), "--robot", "tb3_0"])
        end = time.monotonic() + 60.0
        with pytest.raises(FleetError, match=r"exited with code 2.*restarted 2 times within 60 s \(the start limit\)"):
            while time.monotonic() < end:
                procs.supervise()
                time.sleep(0.05)
        assert p.starts == 3 and p.restarts == 2


def test_a_restart_waits_for_its_delay(tmp_path: Path) -> None:
    with ProcessFleet(tmp_path, restart=RestartPolicy(delay_s=1.0)) as procs:
        p = procs.start("agent", "agent", ["agent", "--fleet", str(tmp_path / "missing.yaml"), "--robot", "tb3_0"])
        must_happen(lambda: not p.running, 30.0)
        assert procs.supervise(now=100.0) == [] and p.died_at == 100.0
        assert procs.supervise(now=100.9) == []
        assert procs.supervise(now=101.0) == ["agent"] and p.starts == 2


def test_without_a_policy_a_death_ends_the_run(tmp_path: Path) -> None:
    with ProcessFleet(tmp_path) as procs:
        p = procs.start("agent", "agent", ["agent", "--fleet", str(tmp_path / "missing.yaml"), "--robot", "tb3_0"])
        must_happen(lambda: not p.running, 30.0)
        with pytest.raises(FleetError, match="exited with code 2"):
            procs.supervise()
