"""Latency compensation: a peer's control point predicted from its last message to the present.

A relative-position message carries the sender's control point and the velocity it applies from then on. A
receiver moves the point on by the message's age, which it measures itself (:meth:`agent.peers.PeerTrack.age_s`:
the time since receipt on its own monotonic clock, plus the message's delay beyond the fastest recent one, which
the track's clock-offset estimate bounds: a stamp beyond its window is refused). The sender's clock is never
trusted beyond that bound, and the prediction never reaches past the staleness timeout (beyond it the data is
stale and not used to move).
"""

from __future__ import annotations

import math


def predicted_point(x: float, y: float, vx: float, vy: float, age_s: float, cap_s: float) -> tuple[float, float]:
    """``(x, y) + (vx, vy) * clamp(age_s, 0, cap_s)``: m, m/s and s (a NaN age predicts nothing)."""
    a = 0.0 if math.isnan(age_s) or age_s <= 0.0 else min(age_s, cap_s)
    return x + vx * a, y + vy * a
