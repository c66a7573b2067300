"""Whole fleets as separate OS processes over a real Zenoh router on a free loopback port.

Each test starts a router, the simulated fleet (each robot behind a router of its own), and an agent, a bridge and
a guard process per robot, and every process ends with the test (``FleetRun`` is a context manager that stops them
all, whatever happens).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent import codec, keys
from agent.codec import ControlVelocity, RelativePosition
from agent.defaults import NS
from agent.errors import CodecError
from agent.fleetfile import build_fleet, load_fleet
from agent.metrics import shape_error
from simfleet.errors import FleetError
from simfleet.launch.cli import message_check, sim_twin, with_faults
from simfleet.launch.fleet import FleetRun, RunOptions, RunResult
from simfleet.launch.processes import REPO_ROOT, child_env, wait_port
from simfleet.world.recorder import bag_counts
from tests.loopback import client, must_happen
from tests.simfleet.launch import fuzz

pytestmark = [pytest.mark.multiprocess, pytest.mark.timeout(300)]

FORM_TIMEOUT_S = 90.0


def moving(run: FleetRun) -> bool:
    """The law is acting: the shape error has come down from the line start's."""
    err = run.monitor.last_error()
    return err is not None and err < 0.8 * run.monitor.errors[0]


def still(run: FleetRun, names: list[str], window_s: float = 1.0) -> float:
    """Largest displacement (m) of ``names`` over ``window_s`` seconds of observation."""
    idx = [run.fleet.robot_names.index(n) for n in names]
    before = run.monitor.current_pose()
    run.wait_until(lambda: False, window_s)
    after = run.monitor.current_pose()
    assert before is not None and after is not None
    return float(np.hypot(*(after[idx, :2] - before[idx, :2]).T).max())


def why_incomplete(run: FleetRun, res: RunResult) -> str:
    """The counts that do not match, and the end of the log of each process that left no report."""
    tails = [f"{n}: " + " | ".join(run.procs.procs[n].log.read_text().splitlines()[-20:]) for n in res.unreported]
    return "\n".join([f"missing {res.missing()}", *tails])


def assert_same_formation_as_sim(run: FleetRun, points: np.ndarray) -> None:
    twin = sim_twin(run.fleet, 60.0)
    tol = run.monitor.tolerance
    assert float(shape_error(twin.points[-1], run.fleet.formation.targets)) < tol
    assert float(shape_error(points[-1], twin.points[-1])) < tol


def test_fleet_up_square_from_a_line_writes_summary_plot_and_a_complete_bag(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "triform",
        "fleet",
        "up",
        "exp1-square-line",
        "--out",
        str(out),
        "--no-progress",
        "--timeout",
        str(FORM_TIMEOUT_S),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240, cwd=REPO_ROOT, env=child_env())
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["converged"] and s["outcome"] == "formed" and s["stopped_because"] == "formation held"
    assert s["placement"] == {"robots_per_process": 1, "agent_and_bridge": "apart"}
    assert s["final_shape_error"] < s["shape_tolerance_m"]
    assert s["sim_twin"]["shape_error_vs_fleet"] < s["shape_tolerance_m"]
    assert s["sim_twin"]["final_shape_error"] < s["shape_tolerance_m"]
    # four Burgers: every pair's clearance is two footprints and L each plus the margin; kept, no body overlapping
    assert s["clearance_m"] == pytest.approx(load_fleet("exp1-square-line").clearance("tb3_0", "tb3_1"))
    assert s["min_clearance_margin_m"] >= 0.0 and s["footprint_overlaps"] == 0
    assert s["min_pair_distance"] == pytest.approx(s["clearance_m"] + s["min_clearance_margin_m"])
    for key in (
        "scenario",
        "method",
        "robot_model",
        "convergence_time_s",
        "max_distance_error",
        "max_area_error",
        "min_pair_distance",
        "final_positions",
        "duration_s",
    ):
        assert key in s
    assert sorted(s["processes"]) == sorted(
        ["simfleet", *(f"{role}-tb3_{i}" for role in ("agent", "bridge", "guard") for i in range(4))]
    )
    # nothing lost: the bag holds every message every process says it published
    m = s["messages"]
    assert m["complete"] and m["missing"] == {} and m["published"] == m["recorded"] > 1000
    counts = bag_counts(out / "bag")
    assert sum(counts.values()) == m["recorded"]
    reports = {f.stem: json.loads(f.read_text()) for f in (out / "reports").glob("*.json")}
    published: dict[str, int] = {}
    for rep in reports.values():
        for k, n in rep["published"].items():
            published["/" + k] = published.get("/" + k, 0) + n
    assert counts == published
    assert {"/tb3_0/odom", "/tb3_0/cmd_vel", "/square/tb3_0/rel/out", "/square/tb3_1/rel/in/tb3_0"} <= set(counts)
    assert s["network"]["totals"]["dropped"] == 0 and s["network"]["totals"]["passed"] > 0
    assert s["latency_s"]["n"] > 100 and 0.0 < s["latency_s"]["p50"] < 0.2
    assert (out / "trajectory.png").read_bytes()[:4] == b"\x89PNG"
    assert "formed" in r.stdout


@pytest.mark.slow  # every robot backend's square in CI listens directly (no emulator) too
def test_hexagon_from_a_line_forms_with_agents_listening_to_each_other_directly(tmp_path: Path) -> None:
    """The real-robot layout: no emulator, each agent subscribes to its neighbours' own keys."""
    data = load_fleet("hexagon-line").spec.model_dump(mode="json", by_alias=True)
    data["network"]["emulated"] = False
    fleet = build_fleet(data, "hexagon, direct", REPO_ROOT / "configs" / "fleets")
    with FleetRun(fleet, tmp_path) as run:
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    assert message_check(res)["complete"], why_incomplete(run, res)
    assert {r["role"] for r in res.reports.values()} == {"agent", "bridge", "guard", "simfleet"}
    assert len(res.reports) == 19 and "network" not in res.reports["simfleet"]
    assert not any("/rel/in/" in k for k in res.published())


@pytest.mark.parametrize("name", [pytest.param("exp1-square-line", marks=pytest.mark.slow), "hexagon-line"])
def test_formation_still_forms_with_20_percent_loss_and_50_ms_latency(tmp_path: Path, name: str) -> None:
    fleet = with_faults(load_fleet(name), 0.2, 0.05, None)
    with FleetRun(fleet, tmp_path) as run:
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    net = res.reports["simfleet"]["network"]["totals"]
    assert 0.15 < net["dropped"] / net["offered"] < 0.25
    assert net["delayed"] == net["passed"] == net["offered"] - net["dropped"]
    assert message_check(res)["complete"], why_incomplete(run, res)


def test_kill_9_of_an_agent_stops_its_robot_and_holds_its_neighbours_and_a_restart_completes(tmp_path: Path) -> None:
    fleet = load_fleet("exp1-square-line")
    victim, nbrs = "tb3_1", ["tb3_0", "tb3_2"]
    with FleetRun(fleet, tmp_path) as run:
        assert run.wait_until(lambda: moving(run), FORM_TIMEOUT_S)
        run.kill(f"agent-{victim}")
        m = run.monitor

        def stopped() -> bool:
            b = m.bridge_status.get(victim)
            agents = [m.agent_status.get(n) for n in nbrs]
            return (
                b is not None
                and b.state == codec.BRIDGE_AGENT_STALE
                and all(a is not None and a.state == codec.STATE_STALE and victim in a.stale_neighbours for a in agents)
            )

        assert run.wait_until(stopped, 20.0)
        halted = [victim, *nbrs]  # their odometry's twist is the command in force: zero once the zeros arrived
        assert run.wait_until(lambda: all(m.twist.get(n) == (0.0, 0.0) for n in halted), 20.0)
        assert still(run, halted) < 0.002
        assert not run.formed()
        run.restart(f"agent-{victim}")
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    assert res.reports[f"bridge-{victim}"]["counters"]["zero_sent"] > 0
    assert run.procs.procs[f"agent-{victim}"].starts == 2


@pytest.mark.slow  # CI kills the router in test_deaths.py
def test_killing_and_restarting_the_router_is_survived(tmp_path: Path) -> None:
    fleet = load_fleet("exp1-square-line")
    with FleetRun(fleet, tmp_path) as run:
        assert run.wait_until(lambda: moving(run), FORM_TIMEOUT_S)
        run.kill("router")
        observer = run.transport
        assert observer is not None
        must_happen(
            lambda: not list(observer.session.info.routers_zid()), what="the monitor's session without a router"
        )
        n_before = run.monitor.messages
        run.restart("router")
        host, port = run.router.split("/", 1)[1].rsplit(":", 1)
        assert wait_port(host, int(port), 30.0)
        assert run.wait_until(lambda: run.monitor.messages > n_before + 200, 60.0)
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    assert all(p.starts == 1 for n, p in run.procs.procs.items() if n != "router")
    assert run.procs.procs["router"].starts == 2


def all_running(run: FleetRun) -> bool:
    """Every agent running and every bridge driving: each stream an agent or a bridge reads has a clock offset."""
    m, names = run.monitor, run.fleet.robot_names
    agents = [m.agent_status.get(r) for r in names]
    bridges = [m.bridge_status.get(r) for r in names]
    return all(a is not None and a.state == codec.STATE_RUNNING for a in agents) and all(
        b is not None and b.state == codec.BRIDGE_DRIVING for b in bridges
    )


def refused_so_far(run: FleetRun, process: str) -> int:
    """What ``process``'s last status says it refused, by decoding, bounds, stamp or sender, in all."""
    role, robot = process.split("-", 1)
    if role == "agent":
        a = run.monitor.agent_status.get(robot)
        return (
            -1
            if a is None
            else int(a.malformed + a.unknown_senders + a.stamp_refused + a.out_of_bounds + a.shape_refused)
        )
    b = run.monitor.bridge_status.get(robot)
    if b is None:
        return -1
    return int(
        b.commands_malformed + b.odom_malformed + b.commands_stamp_refused + b.odom_stamp_refused
        + b.commands_implausible + b.odom_implausible
    )  # fmt: skip


def real_commands_m_s(bag: Path, fleet_name: str, robot: str) -> list[float]:
    """|u| (m/s) of every command ``robot``'s agent published (the forged ones on its key left out)."""
    from rosbags.rosbag2 import Reader

    topic = "/" + keys.command(fleet_name, robot)
    out = []
    with Reader(bag) as reader:
        for _c, _t, raw in reader.messages(connections=[c for c in reader.connections if c.topic == topic]):
            with contextlib.suppress(CodecError):
                u = codec.decode(raw, ControlVelocity)
                if u.robot == robot and u.seq < fuzz.FORGED_SEQ:
                    out.append(float(np.hypot(u.ux, u.uy)))
    return out


FUZZ_ROUNDS_CI = 5
FUZZ_SOAK_MESSAGES = 100_000


@pytest.mark.parametrize(
    "soak", [False, pytest.param(True, marks=[pytest.mark.slow, pytest.mark.timeout(900)], id="soak-1e5")]
)
def test_hostile_payloads_on_every_key_agents_and_bridges_subscribe_to_change_nothing(
    tmp_path: Path, soak: bool
) -> None:
    """Every kind of issue 10 (:mod:`tests.simfleet.launch.fuzz`) on every key, seeded, while the robots move,
    and a fake neighbour 1 km away stamped ahead at 20 Hz throughout: each process counts exactly what was put
    on its keys, per kind and stream; the fleet forms as its twin does; no cmd_vel is non-finite or beyond its
    robot's limits; the victim's commands stay those of the law; the bag holds every message published, plus
    exactly the injected ones that are valid CDR."""
    fleet = load_fleet("exp1-square-line")
    rng = np.random.default_rng(11)
    victim, faked = "tb3_1", "tb3_0"
    ledger = fuzz.Ledger()
    lock = threading.Lock()
    stop = threading.Event()
    with FleetRun(fleet, tmp_path) as run, client(run.router, "intruder") as g:
        targets = fuzz.targets(run.fleet)
        frame = run.fleet.spec.frame
        pubs = {t.key: g.publisher(t.key) for t in targets}
        # every agent's and bridge's subscriptions preceded the token FleetRun waited for: the router has them all
        must_happen(lambda: all(p.matching() for p in pubs.values()), 30.0, "every hostile key routed")
        assert run.wait_until(lambda: moving(run) and all_running(run), FORM_TIMEOUT_S)
        fake_target = next(t for t in targets if t.robot == victim and t.sender == faked)

        def fake_neighbour_at_20_hz() -> None:
            seq = fuzz.FORGED_SEQ
            while not stop.wait(0.05):
                seq += 1
                rel = RelativePosition(faked, frame, time.time_ns() + NS // 100, seq, 1000.0, 0.0)
                raw = codec.encode(rel)
                pubs[fake_target.key].put(raw)
                with lock:
                    ledger.add(fake_target, fuzz.OUT_OF_BOUNDS, raw)

        fake = threading.Thread(target=fake_neighbour_at_20_hz, daemon=True)
        fake.start()
        try:
            n_round = 0
            while n_round < FUZZ_ROUNDS_CI or (soak and ledger.sent < FUZZ_SOAK_MESSAGES):
                for t in targets:
                    for kind, raw in fuzz.payloads(t, frame, rng, big=n_round == 0):
                        pubs[t.key].put(raw)
                        with lock:
                            ledger.add(t, kind, raw)
                n_round += 1
                run.wait_until(lambda: False, 0.1 if soak else 0.2)  # the pace of the injection, and sampling
            assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        finally:
            stop.set()
            fake.join(timeout=10.0)
        procs = sorted({p for p, _, _ in ledger.counted})
        assert run.wait_until(lambda: all(refused_so_far(run, p) >= ledger.total(p) for p in procs), 60.0)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    assert ledger.sent >= (FUZZ_SOAK_MESSAGES if soak else 1500)
    ledger.check(res.reports, fleet)
    assert ledger.counted[(f"agent-{victim}", faked, fuzz.OUT_OF_BOUNDS)] > 50
    assert res.reports[f"agent-{victim}"]["peers"][faked]["accepted"] > 50  # the real one went on meanwhile
    assert res.bag is not None
    assert fuzz.assert_cmd_vel_within_limits(res.bag, fleet) > 400  # at least 5 s of every robot's 20 Hz commands
    law = real_commands_m_s(res.bag, fleet.name, victim)
    assert len(law) > 100 and max(law) <= 2.0 * fuzz.largest_command_m_s(fleet, victim), max(law)
    # the bag holds every message the fleet published; injected payloads that are valid CDR are extra
    assert res.missing() == {k: -n for k, n in sorted(ledger.decodable.items())}
    assert not res.unreported


def test_a_dying_process_ends_the_run_and_every_process(tmp_path: Path) -> None:
    fleet = load_fleet("exp1-square-line")
    with pytest.raises(FleetError, match=r"simfleet \(pid \d+\) exited with code -9"), FleetRun(fleet, tmp_path) as run:
        assert run.wait_until(lambda: run.monitor.current_pose() is not None, 30.0)
        os.killpg(run.procs.procs["simfleet"].pid or 0, signal.SIGKILL)
        run.wait_until(lambda: False, 30.0)
    pids = json.loads((tmp_path / "logs" / "pids.json").read_text())
    assert len(pids) == 14
    assert all(not Path(f"/proc/{pid}").exists() for pid in pids.values())


def test_a_set_interrupt_event_ends_every_wait_of_a_run_even_if_its_signal_was_swallowed(tmp_path: Path) -> None:
    interrupted = threading.Event()
    run = FleetRun(load_fleet("exp1-square-line"), tmp_path, RunOptions(interrupted=interrupted))
    assert not run.wait_until(lambda: False, 0.0, sample=False)  # not set: an ordinary timeout
    interrupted.set()
    with pytest.raises(KeyboardInterrupt):
        run.wait_until(lambda: True, 10.0, sample=False)  # raised before the condition is even asked


def test_ctrl_c_of_fleet_up_ends_every_process_it_started(tmp_path: Path) -> None:
    out = tmp_path / "run"
    # the hexagon from a line takes tens of seconds to form, so it is still running when Ctrl-C comes (the square
    # could form before); its output goes to a file, which never fills up as an unread pipe does
    cmd = [sys.executable, "-m", "triform", "fleet", "up", "hexagon-line", "--out", str(out), "--no-progress"]
    log = (tmp_path / "fleet-up.log").open("wb")
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, env=child_env(), start_new_session=True, stdout=log, stderr=log)
    try:
        pids_file = out / "logs" / "pids.json"

        def all_started() -> bool:
            try:
                return len(json.loads(pids_file.read_text())) == 20  # router, simfleet, 3 per robot
            except (OSError, ValueError):
                return False

        must_happen(all_started, 120.0, "every process started")
        fleet = load_fleet(str(out / "fleet.yaml"))  # the run's own, with the router fleet up chose
        alive: set[str] = set()
        lock = threading.Lock()

        def on_alive(key: str, present: bool) -> None:
            with lock:
                (alive.add if present else alive.discard)(key)

        def up_and_running() -> bool:
            with lock:
                return sum(k.endswith(("/alive/agent", "/alive/bridge")) for k in alive) == 12

        with client(fleet.spec.zenoh.router[0], "watcher") as watcher:
            watcher.watch_liveliness(keys.all_alive(fleet.name), on_alive)
            must_happen(up_and_running, 60.0, "every agent and bridge alive")
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)
        pids: dict[str, Any] = json.loads(pids_file.read_text())
        log.flush()
        assert proc.returncode == 130, (tmp_path / "fleet-up.log").read_text(errors="replace")[-4000:]
        assert all(not Path(f"/proc/{pid}").exists() for pid in pids.values())
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()


def test_children_end_on_their_own_when_fleet_up_is_killed_outright(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "triform", "fleet", "up", "exp1-square-line", "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(
        cmd,
        cwd=REPO_ROOT,
        env=child_env(),
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    pids_file = out / "logs" / "pids.json"
    pids: dict[str, int] = {}
    try:

        def all_started() -> bool:
            nonlocal pids
            try:
                pids = json.loads(pids_file.read_text())
            except (OSError, ValueError):
                return False
            return len(pids) == 14

        must_happen(all_started, 120.0, "every process started")
        os.killpg(proc.pid, signal.SIGKILL)  # no chance to clean up: the children must notice by themselves
        proc.wait(timeout=10)
        must_happen(lambda: not any(Path(f"/proc/{pid}").exists() for pid in pids.values()), 60.0, "every child gone")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for pid in pids.values():  # only if the test failed: do not leave our own children behind
            if Path(f"/proc/{pid}").exists():
                os.killpg(pid, signal.SIGKILL)
