"""Compiled network model of the batch simulator: delayed, lossy, noisy measurements of neighbours.

Agent ``r`` hears agent ``s`` over a directed link with a delay of ``delay`` output steps and a Bernoulli loss
per message (the last received value is held), plus Gaussian noise (m) per coordinate; its own position is
exact, and messages are sampled once per output step. The random numbers come from a counter-based hash of
(trial seed, send step, link, stream), so they do not depend on which other trials share the batch.
"""

from __future__ import annotations

import math

import numpy as np

from simfleet.batch.kernels.field import PX, PY, _jit

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO_M53 = 1.0 / 9007199254740992.0


@_jit
def _mix64(x: np.uint64) -> np.uint64:
    """splitmix64's finalizer: a bijective 64-bit hash."""
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


@_jit
def uniform01(seed: np.uint64, step: int, link: int, stream: int) -> float:
    """A uniform number in [0, 1) from the counter (seed, step, link, stream)."""
    h = _mix64(seed + _GOLDEN * np.uint64(step + 1))
    h = _mix64(h ^ (np.uint64(link) * _M1 + np.uint64(stream) * _GOLDEN))
    return float(h >> _S11) * _TWO_M53


@_jit
def receive(st, q, hist, seeds, b, t, step, links_r, links_s, delay, loss, noise, n):  # type: ignore[no-untyped-def]
    """Deliver lane ``t``'s messages of this step: each link hears its sender ``delay`` steps ago unless lost."""
    depth = hist.shape[1]
    slot = step % depth
    for i in range(n):
        hist[b, slot, i, 0, t] = st[b, PX, i, t]
        hist[b, slot, i, 1, t] = st[b, PY, i, t]
    sent = step - delay
    if sent < 0:
        return
    seed = seeds[b, t]
    for m in range(links_r.shape[0]):
        r = links_r[m]
        s = links_s[m]
        link = r * n + s
        if loss > 0.0 and uniform01(seed, sent, link, 0) < loss:
            continue
        qx = hist[b, sent % depth, s, 0, t]
        qy = hist[b, sent % depth, s, 1, t]
        if noise > 0.0:
            rad = noise * math.sqrt(-2.0 * math.log(1.0 - uniform01(seed, sent, link, 1)))
            ang = 2.0 * math.pi * uniform01(seed, sent, link, 2)
            qx += rad * math.cos(ang)
            qy += rad * math.sin(ang)
        q[b, r, s, 0, t] = qx
        q[b, r, s, 1, t] = qy
