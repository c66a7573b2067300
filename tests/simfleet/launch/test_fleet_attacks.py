"""Bad clocks and forged messages against a whole fleet of processes over a real router on loopback.

Robots whose clocks are minutes off (``TRIFORM_CLOCK_OFFSET_S``), one message stamped 2038 or holding 1e308
on every key agents and bridges read, and a fake neighbour 1 km away at 20 Hz: the fleet forms as it does
without them, and each injected message is found in exactly one refusal counter.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest

from agent import codec, keys
from agent.clock import CLOCK_OFFSET_ENV
from agent.codec import ControlPoint, ControlVelocity, Odometry2D, RelativePosition
from agent.defaults import NS
from agent.fleetfile import Fleet, load_fleet
from agent.transport import Transport
from simfleet.launch.fleet import FleetRun, RunOptions
from tests.loopback import client, must_happen
from tests.simfleet.launch.test_fleet import FORM_TIMEOUT_S, assert_same_formation_as_sim, moving

pytestmark = [pytest.mark.multiprocess, pytest.mark.timeout(300)]

YEAR_2038_NS = 2_145_000_000 * NS
FORGED_SEQ = 2**31
"""Ahead of any real sequence number of these runs: the forged message is judged on its stamp and values."""


def forged_messages(fleet: Fleet, stamp_ns: int, value: float) -> dict[str, tuple[str, str, bytes]]:
    """One well-formed message per key an agent or a bridge reads: key -> (process, counter group, payload)."""
    f, frame = fleet.name, fleet.spec.frame
    out: dict[str, tuple[str, str, bytes]] = {}
    for r in fleet.robot_names:
        pose = ControlPoint(r, frame, stamp_ns, FORGED_SEQ, value, 0.0, 0.0)
        out[keys.pose(f, r)] = (f"agent-{r}", r, codec.encode(pose))
        for n in fleet.neighbours(r):
            rel = RelativePosition(n, frame, stamp_ns, FORGED_SEQ, value, 0.0)
            out[keys.rel_in(f, r, n)] = (f"agent-{r}", n, codec.encode(rel))
        u = ControlVelocity(r, frame, stamp_ns, FORGED_SEQ, 0, codec.STATE_RUNNING, value, 0.0)
        out[keys.command(f, r)] = (f"bridge-{r}", "commands", codec.encode(u))
        odom = Odometry2D(value, 0.0, 0.0, 0.0, 0.0, stamp_ns, f"{r}/odom", f"{r}/base_footprint")
        out[keys.odom(r)] = (f"bridge-{r}", "odometry", codec.encode_odometry(odom))
    return out


def inject(g: Transport, messages: dict[str, tuple[str, str, bytes]]) -> None:
    """Put each message once, after its key has a subscriber (Zenoh's matching status, not a sleep)."""
    pubs = {k: g.publisher(k) for k in messages}
    must_happen(lambda: all(p.matching() for p in pubs.values()), 30.0)
    for k, (_, _, raw) in messages.items():
        pubs[k].put(raw)


def counters_of(report: dict[str, Any], group: str) -> dict[str, Any]:
    """The counters of one stream: an agent's peer (its own robot or a neighbour), a bridge's commands/odometry."""
    return report["peers"][group] if report["role"] == "agent" else report[group]  # type: ignore[no-any-return]


Forged = dict[str, tuple[str, str, bytes]]
"""key -> (the process that reads it, the stream whose counters it lands in, the payload)."""


def refused_exactly(res_reports: dict[str, dict[str, Any]], messages: Forged, kind: str) -> None:
    """Every stream refused exactly the messages injected into it, as ``kind``, and nothing as forged.

    Late messages and rate limiting are not counted against it: a process that starts under load is handed
    the messages that queued meanwhile all at once (:mod:`agent.peers`), and their numbers vary.
    """
    want: dict[tuple[str, str], int] = {}
    for proc, group, _ in messages.values():
        want[(proc, group)] = want.get((proc, group), 0) + 1
    kinds = ("stamp_out_of_window", "out_of_bounds", "implausible_motion", "out_of_order")
    for (proc, group), n in want.items():
        c = counters_of(res_reports[proc], group)
        assert {k: c[k] for k in kinds} == {k: n if k == kind else 0 for k in kinds}, (proc, group, c)
        assert c["accepted"] > 20, (proc, group, c)


def test_robots_10_minutes_ahead_and_behind_form_the_fleet(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """tb3_0's computer runs 10 min ahead, tb3_2's 10 min behind (agent and bridge alike); the robots' own
    odometry stamps stay on the true clock, so each bridge also sees its robot 10 minutes off."""
    monkeypatch.setenv(CLOCK_OFFSET_ENV, "tb3_0=600,tb3_2=-600")
    fleet = load_fleet("exp1-square-line")
    with FleetRun(fleet, tmp_path) as run:
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    skew = {"tb3_0": 600.0, "tb3_1": 0.0, "tb3_2": -600.0, "tb3_3": 0.0}
    for r in fleet.robot_names:
        agent, bridge = res.reports[f"agent-{r}"], res.reports[f"bridge-{r}"]
        for peer, c in agent["peers"].items():
            assert c["offset_s"] == pytest.approx(skew[r] - skew[peer], abs=0.5), (r, peer)
            assert c["stamp_out_of_window"] == c["out_of_order"] == c["clock_jumps"] == 0, (r, peer, c)
        assert bridge["odometry"]["offset_s"] == pytest.approx(skew[r], abs=0.5)
        assert bridge["commands"]["offset_s"] == pytest.approx(0.0, abs=0.5)
        assert bridge["commands"]["stamp_out_of_window"] == bridge["odometry"]["stamp_out_of_window"] == 0


def test_one_2038_message_on_every_key_changes_nothing_but_its_counter(tmp_path: Any) -> None:
    fleet = load_fleet("exp1-square-line")
    with FleetRun(fleet, tmp_path, RunOptions(record=False)) as run, client(run.router, "intruder") as g:
        assert run.wait_until(lambda: moving(run), FORM_TIMEOUT_S)
        messages = forged_messages(run.fleet, YEAR_2038_NS, 0.5)
        inject(g, messages)
        assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    refused_exactly(res.reports, messages, "stamp_out_of_window")


def test_1e308_on_every_key_is_refused_at_once(tmp_path: Any) -> None:
    fleet = load_fleet("exp1-square-line")
    with FleetRun(fleet, tmp_path) as run, client(run.router, "intruder") as g:
        m = run.monitor
        assert run.wait_until(lambda: moving(run) and len(m.agent_status) == len(fleet.robot_names), FORM_TIMEOUT_S)
        before = {r: m.agent_status[r].cycles for r in fleet.robot_names}
        messages = forged_messages(run.fleet, time.time_ns(), 1e308)
        inject(g, messages)

        def two_seconds_on() -> bool:  # every agent has computed 40 more commands since
            return all(m.agent_status[r].cycles >= before[r] + 40 for r in fleet.robot_names)

        assert run.wait_until(two_seconds_on, 30.0)
        res = run.finish()
    for r in fleet.robot_names:
        assert "invalid" not in res.reports[f"agent-{r}"]["counters"]["state_cycles"], r
    refused_exactly(res.reports, messages, "out_of_bounds")


def largest_command_m_s(fleet: Fleet, robot: str) -> float:
    """The largest |u| (m/s) the law gives ``robot`` along the ``triform sim`` twin of ``fleet``."""
    from agent.law import fleet_field, plan
    from simfleet.launch.cli import sim_twin

    g, i = plan(fleet.formation.law_graph()), fleet.index(robot)
    return max(float(np.hypot(*fleet_field(p, g)[i])) for p in sim_twin(fleet, 30.0).points)


def test_a_fake_neighbour_1_km_away_at_20_hz_does_not_steer_the_robot(tmp_path: Any) -> None:
    """Stamped 10 ms ahead of the real one and numbered ahead of it, all along the run. One command computed
    with it would be thousands of m/s; the victim's commands stay within what the real neighbours give."""
    fleet = load_fleet("exp1-square-line")
    victim, faked = "tb3_1", "tb3_0"
    stop, sent = threading.Event(), [0]
    commands: list[float] = []
    with FleetRun(fleet, tmp_path) as run, client(run.router, "intruder") as g:
        g.subscribe(
            keys.command(fleet.name, victim),
            lambda rx: commands.append(float(np.hypot(*codec_u(rx.payload)))),
        )
        pub = g.publisher(keys.rel_in(fleet.name, victim, faked))
        must_happen(pub.matching, 30.0)

        def fake_at_20_hz() -> None:
            seq = 1000
            while not stop.wait(0.05):
                seq += 1
                rel = RelativePosition(faked, fleet.spec.frame, time.time_ns() + NS // 100, seq, 1000.0, 0.0)
                pub.put(codec.encode(rel))
                sent[0] += 1

        th = threading.Thread(target=fake_at_20_hz, daemon=True)
        th.start()
        try:
            assert run.wait_until(run.formed, FORM_TIMEOUT_S)
        finally:
            stop.set()
            th.join(timeout=10.0)
        seen = list(commands)
        m = run.monitor
        run.wait_until(lambda: getattr(m.agent_status.get(victim), "out_of_bounds", -1) >= sent[0], 30.0)
        res = run.finish()
        assert_same_formation_as_sim(run, res.points)
    assert sent[0] > 50 and len(seen) > 100
    assert max(seen) <= 2.0 * largest_command_m_s(fleet, victim), max(seen)
    c = res.reports[f"agent-{victim}"]["peers"][faked]
    assert c["out_of_bounds"] == sent[0] and c["accepted"] > 50, (sent, c)
    assert c["out_of_order"] == c["implausible_motion"] == c["stamp_out_of_window"] == 0


def codec_u(raw: bytes) -> tuple[float, float]:
    u = codec.decode(raw, ControlVelocity)
    return u.ux, u.uy
