"""A fleet across several linked routers: it forms across them, and a cut link between two stops it and its
restoration lets it form again.

Each robot's bridge, guard and agent (and its simulated robot's own router) are on its site's router, the routers
linked as a chain or a mesh (``triform router --connect``); the simulated fleet's network emulator and this
process's monitor are on the first. The cut is a real TCP link between two router processes
(:class:`simfleet.world.tcplink.TcpLink`) closed and reopened; every robot's odometry is heard on its own router,
so also while the link is down.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agent import keys
from agent.fleetfile import load_fleet
from simfleet.launch.fleet import FleetRun, RestartPolicy, RunOptions
from tests.loopback import client
from tests.simfleet.launch.test_deaths import MOVING_M_S, Tap, bound_m, driven_until_zero

pytestmark = [pytest.mark.multiprocess]
ROOT = Path(__file__).resolve().parents[3]
STILL_S = 1.0
"""How long (s, of the robots' own odometry stamps) every robot must stay at zero before the link is restored."""


def test_fleet_up_forms_the_square_across_three_meshed_routers(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "triform", "fleet", "up", "exp1-square-line", "--routers", "3", "--router-links",
           "mesh", "--out", str(out), "--no-progress", "--timeout", "90"]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "formed" and sum(s["messages"]["missing"].values()) == 0
    starts = {p.stem: p.read_text().splitlines()[0] for p in (out / "logs").glob("router*.log")}
    assert sorted(starts) == ["router", "router-1", "router-2"]
    assert starts["router"].count("--connect") == 0
    assert starts["router-1"].count("--connect") == 1 and starts["router-2"].count("--connect") == 2


def zero_for(tap: Tap, since_s: float) -> float:
    """How long (s, odometry stamps) ``tap``'s robot has been at zero twist without a break, counting from no
    earlier than ``since_s``."""
    samples = tap.since(since_s)
    if not samples or samples[-1].v != 0.0 or samples[-1].w != 0.0:
        return 0.0
    k = len(samples) - 1
    while k > 0 and samples[k - 1].v == 0.0 and samples[k - 1].w == 0.0:
        k -= 1
    return samples[-1].stamp_s - samples[k].stamp_s


def test_a_cut_link_between_routers_stops_the_fleet_and_its_restoration_lets_it_form(tmp_path: Path) -> None:
    fleet = load_fleet("exp1-square-line")
    opts = RunOptions(routers=2, cuttable_links=True, restart=RestartPolicy(), record=False)
    with FleetRun(fleet, tmp_path / "run", opts) as run:
        assert set(run.site.values()) == {0, 1} and set(run.links) == {(1, 0)}
        link = run.links[(1, 0)]
        assert link.connections >= 1  # router-1 reached router 0 through it
        names = run.fleet.robot_names
        taps = {r: Tap(r) for r in names}
        sessions = [client(run.robot_routers[r], f"tap {r}").__enter__() for r in names]
        try:
            for t, r in zip(sessions, names, strict=True):
                t.subscribe(keys.odom(r), taps[r].on_odom)

            def moving() -> bool:
                last = [taps[r].last() for r in names]
                return any(s is not None and abs(s.v) >= MOVING_M_S for s in last)

            assert run.wait_until(moving, 60.0), "no robot moved"
            assert not run.formed()
            t_cut = time.time()
            link.cut()

            driven: dict[str, float] = {}

            def all_stopped() -> bool:
                for r in names:
                    if r not in driven and (d := driven_until_zero(taps[r], t_cut)) is not None:
                        driven[r] = d
                return len(driven) == len(names)

            assert run.wait_until(all_stopped, 30.0), f"robots still moving after the cut: {set(names) - set(driven)}"
            for r, d in driven.items():
                assert d <= bound_m(run.fleet, r), f"{r} drove {d:.3f} m after the cut (bound {bound_m(run.fleet, r)})"
            assert run.wait_until(lambda: all(zero_for(taps[r], t_cut) >= STILL_S for r in names), 30.0), (
                "a robot moved again while the link was cut"
            )
            assert not run.formed()
            before = link.connections
            link.restore()
            t_restore = time.monotonic()
            assert run.wait_until(run.formed, 90.0), (
                f"no formation after the link came back: {run.monitor.last_error()}"
            )
            t_formed = time.monotonic() - t_restore
            assert link.connections > before  # router-1 linked to router 0 again, by itself
        finally:
            for t in sessions:
                t.close()
        res = run.finish()
    assert not any(res.restarts.values())  # nothing died: the fleet stopped and recovered on its own
    print(f"after the cut: driven {', '.join(f'{r} {d:.3f} m' for r, d in sorted(driven.items()))}; "
          f"formed {t_formed:.1f} s after the restore")  # fmt: skip
