"""Reshaping live, the agent's logic: a shape is taken from the operator only and validated as a fleet file's
formation; one version at a time; a neighbour's data of another version is never used in a law evaluation; the
safety filter keeps every nearby robot whatever its version."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent import codec
from agent.codec import ControlPoint, FormationShape, RelativePosition
from agent.errors import ConfigError
from agent.fleetfile import Fleet, ShapeLatch, build_fleet
from agent.law import fleet_field, plan
from agent.node import AgentCore, LocalView
from agent.runtime_cli import reshaper

MS = 1_000_000
NS = 1_000_000_000
T0 = 1_700_000_000 * NS
RECTANGLE_STARTS = [[0.8, 0.4], [0.4, 0.4], [0.0, 0.4], [0.0, 0.0], [0.4, 0.0], [0.8, 0.0]]


def fleet(shapes: list[str] | None = None) -> Fleet:
    robots = [{"name": f"tb3_{i}", "start": [x, y, 0.0]} for i, (x, y) in enumerate(RECTANGLE_STARTS)]
    data = {"name": "rh", "formation": "rectangle", "control": {"L": 0.05}, "robots": robots}
    return build_fleet({**data, "shapes": ["hexagon"] if shapes is None else shapes}, "test")


def shape_msg(f: Fleet, formation: str, version: int) -> bytes:
    spec = build_fleet({**f.as_data(), "formation": formation, "shapes": []}, "t").formation.to_spec()
    return codec.encode(FormationShape(T0, version, json.dumps(spec)))


def core_of(f: Fleet, robot: str) -> AgentCore:
    return AgentCore(LocalView.from_fleet(f, robot), reshaper(f, robot))


def feed(core: AgentCore, p: np.ndarray, names: list[str], version: int, seq: int, mono: int) -> None:
    """The own control point and every other robot's relative position (of ``version``), all at ``mono``."""
    me = names.index(core.view.robot)
    core.on_pose(codec.encode(ControlPoint(names[me], "fleet", T0 + mono, seq, *p[me], 0.0)), mono, T0 + mono)
    for j, n in enumerate(names):
        if j != me:
            raw = codec.encode(RelativePosition(n, "fleet", T0 + mono, seq, *p[j], 0.0, 0.0, version))
            core.on_neighbour(n, raw, mono, T0 + mono)


def test_an_agent_takes_a_valid_shape_once_and_ignores_repeats_and_older_versions() -> None:
    f = fleet()
    core = core_of(f, "tb3_0")
    assert (core.version, core.view.neighbours) == (0, ("tb3_1", "tb3_5", "tb3_4"))
    assert core.on_shape(shape_msg(f, "hexagon", 1))
    assert (core.version, core.view.neighbours) == (1, ("tb3_1", "tb3_5"))
    assert not core.on_shape(shape_msg(f, "hexagon", 1))
    assert not core.on_shape(shape_msg(f, "rectangle", 1))
    assert core.on_shape(shape_msg(f, "rectangle", 2)) and core.view.neighbours == ("tb3_1", "tb3_5", "tb3_4")
    c = core.counters
    assert (c.reshapes, c.shape_refused, c.malformed) == (2, 0, 0)


@pytest.mark.parametrize(
    ("formation", "why"),
    [
        ("not json", "not JSON"),
        ('["a", "list"]', "not a mapping"),
        (json.dumps({"agents": 4, "targets": [[0, 0], [1, 0], [1, 1], [0, 1]]}), "four agents for six robots"),
        (json.dumps({"agents": 6, "edges": [{"pair": [0, 1], "k": 0.1}]}), "not rigid"),
        ("[" * 90_000 + "]" * 90_000, "nested deeper than the JSON parser goes (within the codec's size limit)"),
    ],
)
def test_a_shape_that_is_no_formation_of_the_fleet_is_refused_and_counted(formation: str, why: str) -> None:
    f = fleet()
    core = core_of(f, "tb3_2")
    assert not core.on_shape(codec.encode(FormationShape(T0, 1, formation))), why
    assert (core.version, core.counters.shape_refused, core.counters.reshapes) == (0, 1, 0)


def test_a_formation_outside_the_fleets_shapes_is_refused_and_any_goes_when_none_are_listed() -> None:
    core = core_of(fleet(), "tb3_0")
    assert not core.on_shape(shape_msg(fleet(), "hexagon-tuned", 1))
    assert core.counters.shape_refused == 1
    with pytest.raises(ConfigError, match="not one of the fleet's shapes"):
        fleet().reshaped(
            build_fleet({**fleet([]).as_data(), "formation": "hexagon-tuned"}, "t").formation.to_spec(), "x"
        )
    open_fleet = fleet([])
    assert core_of(open_fleet, "tb3_0").on_shape(shape_msg(open_fleet, "hexagon-tuned", 1))


def test_no_law_evaluation_mixes_versions_and_every_evaluation_is_counted_under_its_version() -> None:
    f = fleet()
    hexagon = f.reshaped(f.shapes[0].to_spec(), "t")
    names = f.robot_names
    p = hexagon.formation.targets + np.random.default_rng(1).normal(0.0, 0.05, size=(6, 2))
    core = core_of(f, "tb3_3")
    feed(core, p, names, 0, 1, 0)
    cmd, rel = core.step(5 * MS, T0 + 5 * MS)
    assert cmd.state == codec.STATE_RUNNING and rel is not None and rel.version == 0
    assert core.on_shape(shape_msg(f, "hexagon", 1))
    # the neighbours have not switched yet: their version-0 data is not used, the agent says zero
    feed(core, p, names, 0, 2, 10 * MS)
    cmd, rel = core.step(15 * MS, T0 + 15 * MS)
    assert cmd.state == codec.STATE_STALE and (cmd.ux, cmd.uy) == (0.0, 0.0)
    assert rel is not None and rel.version == 1  # its own message says its version at once
    assert set(core.stale) == set(core.view.neighbours)
    c = core.counters
    assert (c.version_mismatch, c.evaluations) == (1, {"0": 1})
    # they switch: the law of the hexagon, exactly this agent's row of it
    feed(core, p, names, 1, 3, 20 * MS)
    cmd, _ = core.step(20 * MS, T0 + 20 * MS)
    assert cmd.state == codec.STATE_RUNNING
    want = fleet_field(p, plan(hexagon.formation.law_graph()))[names.index("tb3_3")]
    np.testing.assert_allclose([cmd.ux, cmd.uy], want, rtol=1e-9, atol=1e-12)
    c = core.counters
    assert (c.version_mismatch, c.evaluations, c.cycles) == (1, {"0": 1, "1": 1}, 3)
    st = core.status(T0, 0)
    assert (st.version, st.version_mismatch, st.shape_refused) == (1, 1, 0)


def test_the_safety_filter_keeps_a_nearby_robot_of_another_version() -> None:
    f = fleet()
    names = f.robot_names
    core = core_of(f, "tb3_0")
    assert core.on_shape(shape_msg(f, "hexagon", 1))
    p = np.array(RECTANGLE_STARTS, dtype=float)
    p[3] = p[0] + [0.0, 0.5]  # tb3_3, no neighbour of tb3_0 in the hexagon, close by and still at version 0
    feed(core, p, names, 1, 1, 0)
    raw = codec.encode(RelativePosition("tb3_3", "fleet", T0 + MS, 2, *p[3], 0.0, 0.0, 0))
    core.on_neighbour("tb3_3", raw, MS, T0 + MS)
    cmd, _ = core.step(2 * MS, T0 + 2 * MS)
    assert "tb3_3" not in core.view.neighbours
    assert cmd.state == codec.STATE_RUNNING and "tb3_3" in core.near


def test_the_routers_latch_keeps_the_newest_valid_shape_only() -> None:
    f = fleet()
    latch = ShapeLatch(f)
    assert latch.replies("rh/_ops/shape") == []
    assert latch.on_shape(shape_msg(f, "hexagon", 2))
    assert not latch.on_shape(shape_msg(f, "rectangle", 1))  # older
    assert not latch.on_shape(codec.encode(FormationShape(T0, 3, "{}")))  # invalid
    assert not latch.on_shape(b"junk")
    assert not latch.on_shape(codec.encode(FormationShape(T0, 4, "[" * 90_000 + "]" * 90_000)))  # too deep
    assert latch.version == 2 and latch.refused == 3
    [(key, raw)] = latch.replies("rh/_ops/shape")
    late = core_of(f, "tb3_4")
    assert key == "rh/_ops/shape" and late.on_shape(raw) and late.version == 2
