"""The life of every triform process: SIGTERM stops it, a shutdown that hangs still ends with its stacks, and what a
node puts last (with no wait before the session closes) reaches the router, counted in its report."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from agent import codec, keys
from agent.codec import ControlVelocity
from agent.transport import Received
from simfleet.launch.processes import REPO_ROOT, child_env
from tests.loopback import client, must_happen, router_session

CHILD = """
import pathlib, sys, time
import agent.process as proc
proc.EXIT_GRACE_S = 0.5
stop = proc.stop_on_signals()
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
        must_happen(ready.exists, 30.0, what="the child ready")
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


@pytest.mark.multiprocess
def test_an_agents_last_zero_command_arrives_though_its_session_closes_right_after(tmp_path: Path) -> None:
    """A real ``triform agent``: every command after the route exists arrives, the stop command last, as reported."""
    report = tmp_path / "agent.json"
    with router_session() as ep, client(ep, "watcher") as w:
        got: list[ControlVelocity] = []
        w.subscribe(keys.command("square", "tb3_0"), lambda rx: got.append(codec.decode(rx.payload, ControlVelocity)))
        status: list[Received] = []
        w.subscribe(keys.agent_status("square", "tb3_0"), status.append)
        args = ["agent", "--fleet", "exp1-square-line", "--robot", "tb3_0", "--connect", ep, "--report", str(report)]
        log = tmp_path / "agent.log"
        with log.open("wb") as out:
            proc = subprocess.Popen(
                [sys.executable, "-m", "triform", *args], cwd=REPO_ROOT, env=child_env(), stdout=out, stderr=out
            )
            try:
                must_happen(lambda: len(got) >= 5, 60.0, what="five commands from the agent")
                proc.send_signal(signal.SIGTERM)
                assert proc.wait(timeout=30) == 0, log.read_text()
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        rep = json.loads(report.read_text())
        n = rep["published"][keys.command("square", "tb3_0")]
        must_happen(lambda: bool(got) and got[-1].seq == n, what="the stop command last")
    assert got[-1].state == codec.STATE_STOPPED and (got[-1].ux, got[-1].uy) == (0.0, 0.0)
    seqs = [c.seq for c in got]
    assert seqs == list(range(seqs[0], n + 1))  # once the route existed, nothing was lost, the last included
    assert rep["counters"]["cycles"] == rep["loop"]["ticks"] == n - 1
    assert rep["published"][keys.agent_status("square", "tb3_0")] >= len(status) > 0


@pytest.mark.multiprocess
def test_one_agent_process_hosts_two_robots_each_on_its_own_session_with_its_own_report(tmp_path: Path) -> None:
    """``triform agent --robot tb3_0 --robot tb3_1``: each robot's token and commands, each robot's report."""
    robots = ["tb3_0", "tb3_1"]
    with router_session() as ep, client(ep, "watcher") as w:
        got: dict[str, list[ControlVelocity]] = {r: [] for r in robots}
        alive: set[str] = set()
        for r in robots:
            w.subscribe(
                keys.command("square", r), lambda rx, r=r: got[r].append(codec.decode(rx.payload, ControlVelocity))
            )
        w.watch_liveliness(keys.all_alive("square"), lambda key, on: alive.add(key) if on else alive.discard(key))
        args = ["agent", "--fleet", "exp1-square-line", "--connect", ep, "--report-dir", str(tmp_path)]
        args += [a for r in robots for a in ("--robot", r)]
        log = tmp_path / "agents.log"
        with log.open("wb") as out:
            proc = subprocess.Popen(
                [sys.executable, "-m", "triform", *args], cwd=REPO_ROOT, env=child_env(), stdout=out, stderr=out
            )
            try:
                want = {keys.agent_alive("square", r) for r in robots}
                must_happen(lambda: want <= alive and all(len(c) >= 5 for c in got.values()), 60.0, what="both agents")
                proc.send_signal(signal.SIGTERM)
                assert proc.wait(timeout=30) == 0, log.read_text()
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        must_happen(lambda: not (want & alive), what="both tokens gone")
        for r in robots:
            rep = json.loads((tmp_path / f"agent-{r}.json").read_text())
            assert rep["robot"] == r and {keys.command("square", r), keys.agent_status("square", r)} <= set(
                rep["published"]
            )
            assert all(k.startswith(f"square/{r}/") for k in rep["published"])  # its own keys only
            n = rep["published"][keys.command("square", r)]
            must_happen(lambda r=r, n=n: bool(got[r]) and got[r][-1].seq == n, what=f"{r}'s stop command last")
            assert got[r][-1].state == codec.STATE_STOPPED


FAILING_CHILD = """
import json, pathlib, sys, threading
from agent.process import NodeSpec, run_nodes
from agent.zconfig import build_config

class Node:
    def __init__(self, name, t):
        self.name, self.t, self.fail = name, t, threading.Event()
        t.token(f"test/alive/{name}")
        t.subscribe(f"test/fail/{name}", lambda rx: self.fail.set())
    def run(self, stop):
        while not stop.is_set():
            if self.fail.wait(0.05):
                raise RuntimeError(f"{self.name} broke")
    def report(self):
        return {"node": self.name}
    def close(self):
        pass

cfg = lambda: build_config("client", connect=[sys.argv[1]])
out = pathlib.Path(sys.argv[2])
run_nodes([NodeSpec(n, cfg(), lambda t, n=n: Node(n, t), out / f"{n}.json") for n in ("a", "b", "c")])
"""


@pytest.mark.multiprocess
def test_a_node_that_dies_stops_every_node_of_its_process_which_exits_non_zero(tmp_path: Path) -> None:
    with router_session() as ep, client(ep, "watcher") as w:
        alive: set[str] = set()
        w.watch_liveliness("test/alive/*", lambda key, on: alive.add(key) if on else alive.discard(key))
        log = tmp_path / "child.log"
        with log.open("wb") as out:
            proc = subprocess.Popen(
                [sys.executable, "-c", FAILING_CHILD, ep, str(tmp_path)], cwd=REPO_ROOT, env=child_env(), stdout=out,
                stderr=out,
            )  # fmt: skip
            try:
                must_happen(lambda: len(alive) == 3, 60.0, what="three nodes alive")
                pub = w.publisher("test/fail/b")
                must_happen(pub.matching, what="node b subscribed")
                pub.put(b"")
                assert proc.wait(timeout=30) == 1, log.read_text()
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
        must_happen(lambda: not alive, what="every token gone")
    text = log.read_text()
    assert "RuntimeError: b broke" in text and "b failed; every node of this process stopped" in text
    assert [json.loads((tmp_path / f"{n}.json").read_text())["node"] for n in "ac"] == ["a", "c"]
    assert not (tmp_path / "b.json").exists()
