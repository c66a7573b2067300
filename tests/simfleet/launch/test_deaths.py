"""No single process death leaves a robot moving beyond its timeout.

A `fleet up`-style fleet (``FleetRun`` with the restart policy of ``fleet up``: router, simulated robots each
behind a router of its own, and a bridge, a guard and an agent per robot) runs while processes of every kind are
killed with SIGKILL at random moments, one at a time, while the robots they concern are moving. Each death is
measured from the odometry every robot publishes, heard on the robot's own router (so also while the fleet's
router is down): the path a robot drives from the moment of the death until its odometry's twist (the command
in force) is zero. It must stay within what the robot can drive in the fleet's timeout and one period,
``v_max * (timeout + period)`` plus :data:`SLACK_S` of scheduling on a loaded machine. The supervision restarts
the dead process, and the run goes on to the next death.

- ``agent``: its bridge's watchdog sends zero once the last command is ``timeouts.command_s`` old;
- ``bridge``: its guard sees the bridge's liveliness token go and holds the robot at zero;
- ``guard``: nothing stops (a guard sends nothing while the bridge lives); once restarted, the guard is tested by
  its bridge's death at once, and that distance is the one counted;
- ``router`` (the fleet's): the agents lose their neighbours, output zero after ``timeouts.neighbour_s``, and the
  zero reaches each robot through its own router;
- ``simfleet``: the robots die with it (and their routers); the restarted robots come back at rest, odometry at
  zero, as a rebooted TurtleBot3.

The default run makes one death of each kind; ``-m slow`` runs 20 of each and prints the largest distance per kind.
"""

from __future__ import annotations

import itertools
import math
import os
import random
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from agent import codec, keys
from agent.fleetfile import Fleet, load_fleet
from agent.transport import Received, Transport
from simfleet.launch.fleet import FleetRun, RestartPolicy, RunOptions
from tests.loopback import client

pytestmark = [pytest.mark.multiprocess]

KINDS = ("agent", "bridge", "guard", "router", "simfleet")
SLACK_S = 0.1
"""Scheduling allowance (s, at v_max) on top of the timeout and one period: a 2-core machine shared by 17 processes."""
MOVING_M_S = 0.05
"""A robot counts as moving (worth killing something under) above this speed (m/s)."""
UP_S = 180.0
"""How long a restarted process may take to be back (a Python start on a loaded 2-core machine)."""
NO_LIMIT = RestartPolicy(max_restarts=10_000, interval_s=60.0)
"""Restart however often: the deaths come faster than 5 a minute; the start limit has its own test."""


@dataclass
class Sample:
    stamp_s: float
    """The odometry's stamp: wall clock (s) of the simulated robot, the clock deaths are timed on."""
    x: float
    y: float
    v: float
    w: float


@dataclass
class Tap:
    """One robot's odometry as it publishes it, heard on its own router."""

    robot: str
    samples: list[Sample] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_odom(self, rx: Received) -> None:
        o = codec.decode_odometry(rx.payload)
        with self.lock:
            self.samples.append(Sample(o.stamp_ns / 1e9, o.x, o.y, o.linear_x, o.angular_z))

    def since(self, t: float) -> list[Sample]:
        with self.lock:
            return [s for s in self.samples if s.stamp_s >= t]

    def last(self) -> Sample | None:
        with self.lock:
            return self.samples[-1] if self.samples else None

    def before(self, t: float) -> Sample | None:
        with self.lock:
            older = [s for s in self.samples[-100:] if s.stamp_s < t]
        return older[-1] if older else None


def driven_until_zero(tap: Tap, t_death: float) -> float | None:
    """Path (m) driven from ``t_death`` (wall s) to the first sample at zero twist; ``None`` before that sample."""
    after = tap.since(t_death)
    k = next((i for i, s in enumerate(after) if s.v == 0.0 and s.w == 0.0), None)
    if k is None:
        return None
    prev = tap.before(t_death)
    path = after[: k + 1]
    if prev is not None and path and path[0].stamp_s > prev.stamp_s:
        a, b = prev, path[0]  # where the robot was at the death, between the samples around it
        f = (t_death - a.stamp_s) / (b.stamp_s - a.stamp_s)
        path.insert(0, Sample(t_death, a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), a.v, a.w))
    return sum(math.hypot(q.x - p.x, q.y - p.y) for p, q in itertools.pairwise(path))


def bound_m(fleet: Fleet, robot: str) -> float:
    """What ``robot`` can drive in the fleet's longest timeout and longest period, plus :data:`SLACK_S`."""
    s = fleet.spec
    timeout = max(s.timeouts.command_s, s.timeouts.neighbour_s, s.timeouts.pose_s, s.timeouts.odom_s)
    period = 1.0 / min(s.rates.agent_hz, s.rates.bridge_hz)
    return fleet.limits(robot)[0] * (timeout + period + SLACK_S)


class Deaths:
    """Kills of one running fleet and what each robot drove after them."""

    def __init__(self, run: FleetRun, rng: random.Random) -> None:
        self.run, self.rng = run, rng
        self.names = run.fleet.robot_names
        self.taps = {r: Tap(r) for r in self.names}
        self.sessions: list[Transport] = []
        for r in self.names:
            t = client(run.robot_routers[r], f"tap {r}").__enter__()
            self.sessions.append(t)
            t.subscribe(keys.odom(r), self.taps[r].on_odom)
        self.distances: dict[str, list[float]] = {k: [] for k in KINDS}
        self.resets = 0

    def close(self) -> None:
        for t in self.sessions:
            t.close()

    def moving(self, robot: str) -> bool:
        last = self.taps[robot].last()
        return last is not None and abs(last.v) >= MOVING_M_S and time.time() - last.stamp_s < 0.3

    def all_up(self) -> bool:
        m, n = self.run.monitor, len(self.names)
        roles = ("agent", "bridge", "guard")
        return m.alive_count("/alive/sim") == 1 and all(m.alive_count(f"/alive/{r}") == n for r in roles)

    def reset_world(self) -> None:
        """Put the robots back on their start line (a clean restart of the simulated fleet, not a death)."""
        self.resets += 1
        self.run.procs.stop(["simfleet"])
        self.run.procs.start("simfleet", "sim", self.run.procs.procs["simfleet"].args)
        assert self.run.wait_until(self.all_up, UP_S), "the simulated fleet did not come back"

    def wait_moving(self, robots: list[str]) -> None:
        """Until one of ``robots`` is moving (resetting the world when the fleet has come to rest instead)."""
        for _ in range(3):
            if self.run.wait_until(lambda: any(self.moving(r) for r in robots), 20.0):
                return
            self.reset_world()
        raise AssertionError(f"none of {robots} moved")

    def sigkill(self, name: str) -> tuple[float, float]:
        """SIGKILL ``name`` (unasked: the supervision restarts it); wall times (s) just before and after the kill."""
        p = self.run.procs.procs[name]
        starts = p.starts
        before = time.time()
        os.killpg(p.pid or 0, signal.SIGKILL)
        after = time.time()
        assert self.run.wait_until(lambda: p.starts > starts, 30.0), f"{name} was not restarted"
        return before, after

    def measure(self, kind: str, robots: list[str], t_death: float) -> None:
        for r in robots:
            box: list[float] = []

            def stopped(r: str = r, box: list[float] = box) -> bool:
                d = driven_until_zero(self.taps[r], t_death)
                if d is not None:
                    box.append(d)
                return d is not None

            assert self.run.wait_until(stopped, 30.0), f"{r} never came to zero after the {kind} died"
            bound = bound_m(self.run.fleet, r)
            assert box[0] <= bound, f"{r} drove {box[0]:.3f} m after its {kind} died (bound {bound:.3f} m)"
            self.distances[kind].append(box[0])

    def one(self, kind: str) -> None:
        victim = self.rng.choice(self.names)
        robots = [victim] if kind in ("agent", "bridge", "guard") else list(self.names)
        self.wait_moving(robots)
        self.run.wait_until(lambda: False, self.rng.uniform(0.0, 0.5))  # a random moment of the motion
        if kind == "simfleet":
            t = self.sigkill("simfleet")[1]
            assert self.run.wait_until(lambda: all(self.taps[r].since(t) for r in robots), 60.0)
            for r in robots:  # a robot that booted: at rest, odometry from zero
                first = self.taps[r].since(t)[0]
                assert (first.x, first.y, first.v, first.w) == (0.0, 0.0, 0.0, 0.0), f"{r} came back as {first}"
                self.distances[kind].append(0.0)
        elif kind == "guard":
            self.sigkill(f"guard-{victim}")
            assert self.run.wait_until(self.all_up, UP_S)
            self.wait_moving(robots)
            self.measure(kind, robots, self.sigkill(f"bridge-{victim}")[0])
        else:
            name = "router" if kind == "router" else f"{kind}-{victim}"
            self.measure(kind, robots, self.sigkill(name)[0])
        assert self.run.wait_until(self.all_up, UP_S), f"the fleet did not come back after the {kind} died"


def kill_each_kind(tmp_path: Path, per_kind: int, seed: int) -> dict[str, list[float]]:
    fleet = load_fleet("exp1-square-line")
    rng = random.Random(seed)
    order = [k for k in KINDS for _ in range(per_kind)]
    rng.shuffle(order)
    with FleetRun(fleet, tmp_path, RunOptions(restart=NO_LIMIT, record=False)) as run:
        deaths = Deaths(run, rng)
        t0 = time.monotonic()
        try:
            for kind in order:
                deaths.one(kind)
        finally:
            done = sum(len(d) for k, d in deaths.distances.items() if k not in ("router", "simfleet"))
            done += sum(len(deaths.distances[k]) // len(fleet.robot_names) for k in ("router", "simfleet"))
            print(f"\n{done} deaths in {time.monotonic() - t0:.0f} s, {deaths.resets} resets of the world")
            deaths.close()
        res = run.finish()
    assert {k: n for k, n in res.restarts.items() if n} == {k: n for k, n in run.procs.restarts().items() if n}
    assert sum(res.restarts.values()) == len(order) + per_kind  # a guard's death is followed by its bridge's
    for r in fleet.robot_names:
        assert res.reports[f"guard-{r}"]["counters"]["link_errors"] == 0
    bounds = {r: bound_m(fleet, r) for r in fleet.robot_names}
    print(f"\nbound {max(bounds.values()):.3f} m; per kind: n, max distance (m), mean (m)")
    for k, ds in deaths.distances.items():
        print(f"  {k:8s} {len(ds):3d} {max(ds):.4f} {sum(ds) / len(ds):.4f}")
    return deaths.distances


@pytest.mark.timeout(420)
def test_a_death_of_each_kind_leaves_no_robot_moving_beyond_its_timeout(tmp_path: Path) -> None:
    kill_each_kind(tmp_path, 1, seed=1)


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_twenty_deaths_of_each_kind_leave_no_robot_moving_beyond_its_timeout(tmp_path: Path) -> None:
    kill_each_kind(tmp_path, 20, seed=2)
