"""The simulator's compiled fleet filter against :class:`agent.safety.FleetFilter` on random crowded states."""

from __future__ import annotations

import numpy as np
import pytest

from agent.safety import FleetFilter, SafetyParams
from simfleet.sim.filter import CompiledFleetFilter


@pytest.mark.parametrize("limits", ["unicycle", "disc", "none"])
def test_the_compiled_step_equals_the_numpy_one_agent_for_agent(limits: str) -> None:
    rng = np.random.default_rng(7)
    n, h = 12, 0.01
    params = SafetyParams(sensing_range_m=1.0)
    clearance = rng.uniform(0.15, 0.3, (n, n))
    clearance = 0.5 * (clearance + clearance.T)
    kw: dict[str, float | None] = {
        "unicycle": {"v_max": 0.22, "lateral_max": 0.07 * 2.84},
        "disc": {"v_max": 0.3, "lateral_max": None},
        "none": {"v_max": None, "lateral_max": None},
    }[limits]
    seen = {"blocked": 0, "infeasible": 0, "escaping": 0, "started": 0, "stall": 0}
    for _ in range(60):
        p = rng.uniform(-0.6, 0.6, (n, 2))
        u_nom = rng.normal(0.0, 0.3, (n, 2))
        heading = rng.uniform(-np.pi, np.pi, n) if limits == "unicycle" else None
        clock = rng.uniform(0.0, 1.0, n)
        stall0 = np.where(clock < 0.3, params.stall_hold_s - 0.5 * h, 0.0)
        left0 = np.where(clock > 0.7, 0.5, 0.0)
        want_f, got_f = FleetFilter(params, clearance, **kw), CompiledFleetFilter(params, clearance, **kw)
        for f in (want_f, got_f):
            f.stall_s, f.escape_left_s = stall0.copy(), left0.copy()
        want, got = want_f.step(p, u_nom, h, heading), got_f.step(p, u_nom, h, heading)
        np.testing.assert_allclose(got.u, want.u, rtol=0, atol=1e-12)
        for name in ("blocked", "n_active", "infeasible", "escaping", "started"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
        np.testing.assert_allclose(got.stall_s, want.stall_s, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.escape_left_s, want.escape_left_s, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(got_f.stall_s, stall0)  # step changes nothing; commit keeps it
        for name in ("blocked", "infeasible", "escaping", "started"):
            seen[name] += int(getattr(want, name).sum())
        seen["stall"] += int((want.stall_s > 0).sum())
    assert min(seen.values()) > 0, seen
