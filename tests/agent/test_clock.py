"""The rehearsal clock offset: one variable, per robot or for all, refused when malformed."""

from __future__ import annotations

import time

import pytest

from agent.clock import CLOCK_OFFSET_ENV, offset_ns, parse_offsets, wall_clock
from agent.defaults import NS
from agent.errors import ConfigError


def test_offsets_per_robot_or_for_every_one() -> None:
    env = {CLOCK_OFFSET_ENV: "tb3_0=600, tb3_2=-600"}
    assert offset_ns("tb3_0", env) == 600 * NS and offset_ns("tb3_2", env) == -600 * NS
    assert offset_ns("tb3_1", env) == 0 and offset_ns(None, {}) == 0
    everyone = {CLOCK_OFFSET_ENV: "-1.5,tb3_0=2"}
    assert offset_ns("tb3_1", everyone) == -3 * NS // 2 and offset_ns("tb3_0", everyone) == 2 * NS


def test_the_shifted_clock_runs_with_the_real_one() -> None:
    assert wall_clock("tb3_1", {}) is time.time_ns
    ahead = wall_clock("tb3_0", {CLOCK_OFFSET_ENV: "tb3_0=600"})
    before = time.time_ns()
    assert before + 600 * NS <= ahead() <= time.time_ns() + 600 * NS


@pytest.mark.parametrize("text", ["tb3_0=soon", "tb 3=1", "1e30", "nan", "tb3_0=inf"])
def test_a_malformed_offset_is_refused_naming_the_variable(text: str) -> None:
    with pytest.raises(ConfigError, match=CLOCK_OFFSET_ENV):
        parse_offsets(text)
