"""The operator's leader without I/O: feed-forward, the correction towards where it has led the centroid, when it
is done; path files."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from agent.errors import ConfigError
from agent.fleetfile import load_fleet
from agent.reference import Reference
from bridge.move import ARRIVED_M, SETTLE_S, LeaderSchedule, leader_for, load_path

REF = Reference(np.array([[0.0, 0.0], [1.0, 0.0]]), 0.05)


def schedule(origin: list[float] | None = None) -> LeaderSchedule:
    return LeaderSchedule(REF, "fleet", 0.05, v_cap_mps=0.075, origin=None if origin is None else np.array(origin))


def test_without_the_centroid_the_leader_is_feed_forward_alone() -> None:
    np.testing.assert_allclose(schedule().velocity(1.0, np.array([5.0, 5.0])), [0.05, 0.0])
    np.testing.assert_allclose(schedule([0.0, 0.0]).velocity(1.0, None), [0.05, 0.0])


def test_a_lagging_centroid_is_pulled_towards_where_the_leader_has_led_it_within_the_cap() -> None:
    s = schedule([2.0, 1.0])
    on_track = np.array([2.0 + 0.05 * 1.05, 1.0])
    np.testing.assert_allclose(s.velocity(1.0, on_track), [0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(s.velocity(1.0, on_track - [0.0, 0.01]), [0.05, 0.01], atol=1e-12)
    far = s.velocity(1.0, on_track - [0.0, 1.0])
    assert np.hypot(*far) == pytest.approx(0.075)
    np.testing.assert_allclose(s.velocity(100.0, np.array([3.0, 1.0])), [0.0, 0.0], atol=1e-12)


def test_done_when_walked_and_arrived_or_given_up_waiting() -> None:
    s = schedule([0.0, 0.0])
    assert not s.done(REF.end_s - 0.1, np.array([1.0, 0.0]))
    assert s.done(REF.end_s, np.array([1.0, ARRIVED_M / 2]))
    assert not s.done(REF.end_s + 1.0, np.array([0.9, 0.0]))
    assert s.done(REF.end_s + SETTLE_S, np.array([0.9, 0.0]))
    assert s.miss_m(np.array([0.9, 0.0])) == pytest.approx(0.1)


def test_a_leader_the_robots_cannot_keep_up_with_is_refused() -> None:
    fleet = load_fleet("exp1-square-line")
    with pytest.raises(ConfigError, match=re.escape("speed: 0.25 m/s is not below the slowest robot's 0.2 m/s")):
        leader_for(fleet, REF.waypoints, 0.25, "x")
    assert leader_for(fleet, REF.waypoints, 0.1, "x").speed_mps == 0.1


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("path: [[0, 0]]\n", "path: List should have at least 2 items"),
        ("path: [[1, 1], [1, 1]]\n", "path: its waypoints are all the same point"),
        ("path: [[0, 0], [.nan, 1]]\n", "path[1][0]"),
        ("waypoints: []\n", "path: Field required"),
    ],
)
def test_a_bad_path_file_is_refused_naming_the_field(tmp_path: Path, text: str, problem: str) -> None:
    f = tmp_path / "p.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_path(f)
    assert any(problem in p for p in err.value.problems), err.value.problems
