"""``triform fleet status``'s logic: states, rates on the sender's clock, latency, last command, robots not heard."""

from __future__ import annotations

import dataclasses

from rich.console import Console

from agent import codec
from agent.codec import AgentStatus, BridgeStatus, ControlVelocity
from bridge.fleetstatus import FleetWatch, status_table

NS = 1_000_000_000


def agent(robot: str, stamp_s: float, cycles: int) -> AgentStatus:
    return AgentStatus(robot, int(stamp_s * NS), codec.STATE_RUNNING, (), cycles, 0, 0, 0, 0, 0)


def bridge(robot: str, stamp_s: float, cmd: int, odom: int, state: int, latched: bool = False) -> BridgeStatus:
    return BridgeStatus(robot, int(stamp_s * NS), state, odom, 0, cmd, 0, cmd, 0, 0, 0.012, 0.034, latched=latched)


def test_rows_give_states_rates_latency_and_the_last_command() -> None:
    now = [0]
    w = FleetWatch("sq", ["tb3_0", "tb3_1"], heard_s=2.0, mono_ns=lambda: now[0])
    w.on_agent(agent("tb3_0", 100.0, 0), 0)
    w.on_agent(agent("tb3_0", 100.5, 10), 0)
    w.on_bridge(bridge("tb3_0", 7.0, 0, 0, codec.BRIDGE_DRIVING), 0)
    w.on_bridge(bridge("tb3_0", 7.5, 10, 10, codec.BRIDGE_STOPPED, latched=True), 0)
    w.on_bridge(bridge("tb3_0", 7.2, 99, 99, codec.BRIDGE_DRIVING), 0)  # a straggler: ignored
    w.on_command(ControlVelocity("tb3_0", "fleet", 1, 1, 0, codec.STATE_RUNNING, 0.1, -0.2), 0)
    w.on_alive("sq/tb3_0/alive/bridge", True)
    w.on_alive("sq/tb3_0/alive/agent", True)
    w.on_alive("sq/tb3_0/alive/guard", True)
    w.on_alive("sq/tb3_0/alive/guard", False)
    now[0] = NS
    a, b = w.rows()
    assert (a.agent, a.bridge, a.latched, a.heard) == ("running", "stopped", True, True)
    assert (a.agent_hz, a.cmd_hz, a.odom_hz) == (20.0, 20.0, 20.0)
    assert (a.latency_p50_ms, a.latency_p99_ms) == (12.0, 34.0)
    assert a.command == (0.1, -0.2) and a.command_age_s == 1.0 and a.alive == ("agent", "bridge")
    assert a.version == 0
    assert (b.agent, b.bridge, b.heard, b.command, b.alive, b.version) == (None, None, False, None, (), None)
    assert not w.all_heard()
    now[0] = 3 * NS  # nothing since: not heard any more
    a, _ = w.rows()
    assert (a.agent, a.bridge, a.command, a.heard) == (None, None, None, False) and a.command_age_s == 3.0


def test_the_table_marks_latched_robots_and_robots_not_heard() -> None:
    w = FleetWatch("sq", ["tb3_0", "tb3_1"], heard_s=2.0, mono_ns=lambda: 0)
    w.on_agent(dataclasses.replace(agent("tb3_0", 1.0, 0), version=2), 0)
    w.on_bridge(bridge("tb3_0", 1.0, 0, 0, codec.BRIDGE_STOPPED, latched=True), 0)
    console = Console(width=250, record=True)
    console.print(status_table("sq", w.rows()))
    text = console.export_text()
    assert "fleet sq: 1 of 2 robots heard" in text
    assert "stopped (latched)" in text and text.count("not heard") == 2
    assert " v2 " in text  # the formation version tb3_0's agent computes in
