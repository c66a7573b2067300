"""Latency compensation's arithmetic: a point moved on by its velocity times its age, never past the cap."""

from __future__ import annotations

import math

import pytest

from agent.predict import predicted_point


def test_a_point_is_moved_on_by_its_velocity_times_its_age() -> None:
    assert predicted_point(1.0, -2.0, 0.2, -0.1, 0.25, 0.5) == pytest.approx((1.05, -2.025), abs=1e-15)


@pytest.mark.parametrize("age_s", [0.5, 0.75, 3600.0, math.inf])
def test_the_prediction_stops_at_the_cap(age_s: float) -> None:
    assert predicted_point(0.0, 0.0, 0.2, 0.1, age_s, 0.5) == pytest.approx((0.1, 0.05), abs=1e-15)


@pytest.mark.parametrize("age_s", [0.0, -1.0, -math.inf, math.nan])
def test_no_age_or_a_negative_or_undefined_one_predicts_nothing(age_s: float) -> None:
    assert predicted_point(3.0, 4.0, 0.2, 0.1, age_s, 0.5) == (3.0, 4.0)
