"""The safety filter across processes: two robots that share no edge cross paths, and the recorded odometry keeps
every pair at or above its clearance (the law alone brings them within millimetres of each other)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent import codec
from agent.fleetfile import Fleet, build_fleet
from agent.kinematics import control_point
from bridge.tb3 import Placement
from simfleet.launch.fleet import FleetRun
from simfleet.sim.engine import run_scenario
from simfleet.world.scenario import build_scenario

pytestmark = [pytest.mark.multiprocess, pytest.mark.timeout(180)]

REFLECTED = [[-0.7, -0.7], [-0.7, 0.7], [0.7, 0.7], [0.7, -0.7]]
"""The square's corners with tb3_1 and tb3_3 swapped: the area terms turn the square over, so those two (not
neighbours: the edges are 0-1, 1-2, 2-3, 0-3, 0-2) cross the 0-2 diagonal towards each other."""


def crossing_fleet() -> Fleet:
    return build_fleet(
        {
            "name": "cross",
            "formation": "square",
            "control": {"L": 0.05, "v_max": 0.2, "w_max": 0.9},
            "robots": [
                {"name": f"tb3_{i}", "model": "burger", "start": [x, y, 0.0]} for i, (x, y) in enumerate(REFLECTED)
            ],
        },
        "crossing",
    )


def sides(p: np.ndarray) -> tuple[float, float]:
    """Which side of the 0-2 diagonal tb3_1 and tb3_3 are on (the sign of a cross product each)."""
    d = p[2] - p[0]
    return tuple(float(np.sign(d[0] * (p[k, 1] - p[0, 1]) - d[1] * (p[k, 0] - p[0, 0]))) for k in (1, 3))  # type: ignore[return-value]


def test_without_the_filter_the_two_would_pass_closer_than_their_clearance() -> None:
    f = crossing_fleet()
    sc = build_scenario(
        {
            "name": "crossing, the law alone",
            "formation": f.formation.to_spec(),
            "robot": {"model": "unicycle", "L": 0.05, "v_max": 0.2, "w_max": 0.9, "turtlebot3": "burger"},
            "start": {"positions": REFLECTED, "headings": [0.0] * 4},
            "duration": 10.0,
            "dt": 0.05,
            "safety": {"enabled": False},
        },
        "crossing",
    )
    p = run_scenario(sc).points
    assert float(np.hypot(*(p[:, 1] - p[:, 3]).T).min()) < 0.1 * f.clearance("tb3_1", "tb3_3")


def odometry_points(bag: Path, fleet: Fleet) -> np.ndarray:
    """Every robot's control point (T, N, 2) at the first robot's odometry stamps, the others' interpolated
    linearly between their own samples (the simulated robots publish in turn, at different instants of the period,
    as independent robots do; a 20 Hz sample of a robot at 0.2 m/s is 1 cm from the next)."""
    from rosbags.rosbag2 import Reader

    names = fleet.robot_names
    place = [Placement(*r.start) for r in fleet.spec.robots]
    samples: list[list[tuple[int, float, float, float]]] = [[] for _ in names]
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.msgtype == codec.ODOMETRY]
        for conn, _t, raw in reader.messages(connections=conns):
            i = names.index(conn.topic.strip("/").split("/")[0])
            o = codec.decode_odometry(raw)
            samples[i].append((o.stamp_ns, *place[i].to_fleet(o.x, o.y, o.yaw)))
    tracks = [np.array(sorted(s)) for s in samples]
    cps = [(t[:, 0], control_point(t[:, 1:], fleet.spec.control.L)) for t in tracks]
    lo, hi = max(t[0] for t, _ in cps), min(t[-1] for t, _ in cps)
    at = cps[0][0][(cps[0][0] >= lo) & (cps[0][0] <= hi)]
    return np.stack([np.stack([np.interp(at, t, p[:, k]) for k in range(2)], axis=-1) for t, p in cps], axis=1)


def test_with_the_filter_the_recorded_odometry_keeps_every_pair_at_or_above_its_clearance(tmp_path: Path) -> None:
    fleet = crossing_fleet()
    with FleetRun(fleet, tmp_path) as run:
        start = sides(np.array(REFLECTED))

        def crossed() -> bool:
            pose = run.monitor.current_pose()
            return pose is not None and all(
                a != b for a, b in zip(sides(control_point(pose, fleet.spec.control.L)), start, strict=True)
            )

        run.wait_until(crossed, 60.0, "tb3_1 and tb3_3 crossing the diagonal")
        res = run.finish()
    assert res.bag is not None
    p = odometry_points(res.bag, fleet)
    assert len(p) > 100
    names = fleet.robot_names
    closest: dict[str, Any] = {}
    for i in range(4):
        for j in range(i + 1, 4):
            d = float(np.hypot(*(p[:, i] - p[:, j]).T).min())
            closest[f"{names[i]}-{names[j]}"] = (d, fleet.clearance(names[i], names[j]))
    assert all(d >= c for d, c in closest.values()), closest
    agents = {n: res.reports[f"agent-{n}"]["counters"] for n in ("tb3_1", "tb3_3")}
    assert all(c["filter_active"] > 0 for c in agents.values()), agents
