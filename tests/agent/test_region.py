"""Proximity by region: the cells cover every point within the hearing range wherever the agent is within its
hysteresis, fleets choose it by size, and a real agent on real Zenoh hears the robots of the cells near it only."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import pytest

from agent import codec, keys
from agent.codec import ControlPoint, RelativePosition
from agent.errors import ConfigError
from agent.fleetfile import CELLS_ABOVE, build_fleet
from agent.node import AgentNode, LocalView
from agent.peers import point_speed_m_s
from agent.region import Region, RegionSpec, cell_of, cells_within, hearing_range_m
from tests.loopback import client, must_happen, router_session


def test_cells_within_are_exactly_the_cells_with_a_point_in_the_disc() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        x, y = rng.uniform(-5, 5, 2)
        r, c = rng.uniform(0.1, 3.0), rng.uniform(0.2, 2.0)
        got = cells_within(x, y, r, c)
        for px, py in rng.uniform(-1, 1, (300, 2)) * r + (x, y):  # every point of the disc is in a listed cell
            if (px - x) ** 2 + (py - y) ** 2 <= r * r:
                assert cell_of(px, py, c) in got
        for i, j in got:  # and every listed cell reaches into the disc (its nearest point)
            nx, ny = min(max(x, i * c), (i + 1) * c), min(max(y, j * c), (j + 1) * c)
            assert (nx - x) ** 2 + (ny - y) ** 2 <= r * r + 1e-12


def test_a_moving_agent_always_listens_on_the_cell_of_every_point_within_its_hearing_range() -> None:
    rng = np.random.default_rng(4)
    region = Region(RegionSpec(cell_m=1.0, radius_m=2.3, hysteresis_m=0.5))
    p = np.zeros(2)
    moves = 0
    for _ in range(2000):
        p += rng.normal(0.0, 0.05, 2)
        changed = region.follow(*p)
        moves += changed is not None
        if changed is not None:
            added, dropped = changed
            assert not added & dropped and region.cells >= added and not region.cells & dropped
        for q in p + rng.uniform(-2.3, 2.3, (20, 2)):
            if np.hypot(*(q - p)) <= 2.3:
                assert cell_of(*q, 1.0) in region.cells
    assert 10 < moves < 1000  # it moves its cells, but not at every step
    assert region.follow(*p) is None  # where it stands now is the anchor's hysteresis


def grid_data(n_side: int, **network: Any) -> dict[str, Any]:
    targets = [[float(i), float(j)] for j in range(n_side) for i in range(n_side)]
    return {
        "name": "grid",
        "formation": {"name": "grid", "agents": len(targets), "targets": targets},
        "robots": [{"name": f"tb3_{k}", "start": [x * 1.2, y * 1.2, 0.0]} for k, (x, y) in enumerate(targets)],
        "network": {"emulated": False, **network},
    }


def test_fleets_listen_by_region_above_a_size_or_when_asked_and_never_through_the_emulator() -> None:
    small, big = build_fleet(grid_data(3), "t"), build_fleet(grid_data(4), "t")
    assert len(small.spec.robots) <= CELLS_ABOVE < len(big.spec.robots)
    assert small.region() is None
    spec = big.region()
    assert spec is not None and spec.cell_m == big.spec.safety.sensing_range_m / 2 == 2 * spec.hysteresis_m
    assert spec.radius_m == pytest.approx(hearing_range_m(2.0, point_speed_m_s("burger", big.spec.control.L), 0.5))
    assert build_fleet(grid_data(3, proximity="cells", cell_m=0.75), "t").region() == RegionSpec(
        0.75, spec.radius_m, 0.375
    )
    assert build_fleet(grid_data(4, proximity="all"), "t").region() is None
    emulated = grid_data(4)
    emulated["network"]["emulated"] = True
    assert build_fleet(emulated, "t").region() is None
    assert big.with_safety(False).region() is None


def test_cells_too_small_for_the_hearing_range_are_refused_naming_the_field() -> None:
    with pytest.raises(ConfigError) as err:
        build_fleet(grid_data(4, proximity="cells", cell_m=0.05), "grid.yaml")
    assert [p for p in err.value.problems if p.startswith("network.cell_m: 0.05 m cells")]
    with pytest.raises(ConfigError) as err:
        build_fleet(grid_data(4, proximity="rings"), "grid.yaml")
    assert any("network.proximity" in p for p in err.value.problems)


@pytest.mark.multiprocess
def test_an_agent_listening_by_region_hears_the_cells_near_it_and_moves_them_with_it() -> None:
    fleet = build_fleet(grid_data(4), "grid")
    view = LocalView.from_fleet(fleet, "tb3_0")
    spec = view.region
    assert spec is not None and spec.cell_m == 1.0
    far = next(n for n in view.peers if n not in view.neighbours and n != "tb3_15")
    nbr = view.neighbours[0]
    stop = threading.Event()
    with router_session() as ep, client(ep, "agent") as at, client(ep, "bridge and others") as w:
        node = AgentNode(view, at)
        runner = threading.Thread(target=node.run, args=(stop,), daemon=True)
        own: list[str] = []
        w.subscribe("grid/tb3_0/rel/near/**", lambda rx: own.append(rx.key))
        pose = w.publisher(keys.pose("grid", "tb3_0"))
        near_cell = w.publisher(keys.rel_near("grid", far, (2, 0)))  # 1.5 m away: within hearing range
        far_cell = w.publisher(keys.rel_near("grid", far, (6, 0)))  # 5.5 m away; 3.5 m from (2, 0) once there
        nbr_cell = w.publisher(keys.rel_near("grid", nbr, (1, 0)))
        seq = [0]

        def put_pose(x: float) -> None:
            seq[0] += 1
            pose.put(codec.encode(ControlPoint("tb3_0", "fleet", time.time_ns(), seq[0], x, 0.5, 0.0)))

        runner.start()
        try:
            must_happen(lambda: (put_pose(0.5), near_cell.matching())[1], what="the agent on the cells near it")
            assert not far_cell.matching()
            must_happen(lambda: (put_pose(0.5), bool(own))[1], what="its own point under its cell")
            assert own[-1] == "grid/tb3_0/rel/near/0/0"
            for k in range(1, 4):
                near_cell.put(codec.encode(RelativePosition(far, "fleet", time.time_ns(), k, 2.5, 0.5)))
                nbr_cell.put(codec.encode(RelativePosition(nbr, "fleet", time.time_ns(), k, 1.5, 0.5)))
            must_happen(lambda: node.core.peers()[far]["accepted"] == 3, what="the near robot heard")
            assert node.core.peers()[nbr]["accepted"] == 0  # a neighbour is heard on its own key, not twice
            must_happen(lambda: (put_pose(6.5), far_cell.matching() and not near_cell.matching())[1],
                        what="the agent's cells following it")  # fmt: skip
            must_happen(lambda: own[-1] == "grid/tb3_0/rel/near/6/0", what="its own point under its new cell")
        finally:
            stop.set()
            runner.join(10)
    rep = node.report()
    assert rep["region"] == {"cells": len(cells_within(6.5, 0.5, spec.radius_m + spec.hysteresis_m, 1.0)), "moves": 2}
    assert not any(k.startswith("grid/*/rel/out") for k in rep["received"])
