"""Where Monte-Carlo trials start, and target shapes for large formations.

Each trial ``t`` of an experiment with seed ``S`` has its own seed, derived from ``(S, t)`` alone, and its start
is drawn from that seed only: a trial can be rebuilt without the others, and both methods meet the same starts.

Starts (poses (N, 3): position of the robot and heading in rad):

- ``random``: uniform in a square box around the origin, every pair farther apart than 1.5 delta (points drawn
  one after another and redrawn while too close, as the scenario format's ``random`` start does); headings
  uniform.
- ``line``: agents 0..N-1 in order along a segment of random centre and direction, 0.35..0.6 m apart (as in the
  paper's line starts); unicycle headings along the line.
- ``shuffled-line``: the same segment, agents in a random order.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

from agent.formation import Formation
from agent.types import FloatArray

StartKind = Literal["random", "line", "shuffled-line"]
START_KINDS: tuple[StartKind, ...] = ("random", "line", "shuffled-line")
LINE_SPACING_M = (0.35, 0.6)
ShapeKind = Literal["grid", "disk", "letter"]
SHAPE_KINDS: tuple[ShapeKind, ...] = ("grid", "disk", "letter")


def trial_seeds(seed: int, trials: NDArray[np.int64]) -> NDArray[np.uint64]:
    """A 64-bit seed per trial index, from ``(seed, trial)`` alone: ``SeedSequence([seed, trial])``'s first
    64-bit word of state, computed for every trial at once (:func:`_seed_sequence_words`) while both fit in 32 bits.
    """
    t = np.asarray(trials, dtype=np.int64)
    if 0 <= seed < 2**32 and (t.size == 0 or (t.min() >= 0 and t.max() < 2**32)):
        return _seed_sequence_words(seed, t.astype(np.uint32))
    return np.array(
        [np.random.SeedSequence([seed, int(k)]).generate_state(1, np.uint64)[0] for k in t], dtype=np.uint64
    )


_INIT_A, _MULT_A, _INIT_B, _MULT_B = 0x43B0D7E5, 0x931E8875, 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R, _POOL = 0xCA01F9DD, 0x4973F715, 4


def _seed_sequence_words(seed: int, trials: NDArray[np.uint32]) -> NDArray[np.uint64]:
    """``np.random.SeedSequence([seed, t]).generate_state(1, np.uint64)[0]`` for each ``t`` (numpy's hash
    of the entropy words into its pool of four 32-bit words, then two words drawn from the pool), in uint32
    arithmetic over all trials (a test checks it against SeedSequence)."""
    u32 = np.uint32
    hash_const = [u32(_INIT_A)]

    def hashmix(value: NDArray[np.uint32]) -> NDArray[np.uint32]:
        value = value ^ hash_const[0]
        hash_const[0] = u32(hash_const[0] * u32(_MULT_A))
        value = value * hash_const[0]
        return value ^ (value >> u32(16))

    def mix(x: NDArray[np.uint32], y: NDArray[np.uint32]) -> NDArray[np.uint32]:
        r = (u32(_MIX_L) * x - u32(_MIX_R) * y).astype(np.uint32)
        return r ^ (r >> u32(16))

    with np.errstate(over="ignore"):
        entropy = [np.full(len(trials), seed, dtype=np.uint32), trials.astype(np.uint32)]
        zero = np.zeros(len(trials), dtype=np.uint32)
        pool = [hashmix(entropy[i] if i < len(entropy) else zero) for i in range(_POOL)]
        for src in range(_POOL):
            for dst in range(_POOL):
                if src != dst:
                    pool[dst] = mix(pool[dst], hashmix(pool[src]))
        words = []
        h = u32(_INIT_B)
        for i in range(2):
            v = pool[i] ^ h
            h = u32(h * u32(_MULT_B))
            v = v * h
            words.append(v ^ (v >> u32(16)))
    out: NDArray[np.uint64] = words[0].astype(np.uint64) | (words[1].astype(np.uint64) << np.uint64(32))
    return out


BODY_BOX_FACTOR = 0.75
"""With bodies the box's half-width is at least this times the separation times the square root of the number of
robots: a box of side ``1.5 sep sqrt(n)``, where ``n`` discs of radius ``sep / 2`` take about a third of it."""


def box_half_width(formation: Formation) -> float:
    """Half-width (m) of the random-start box: 1 m, or 1.5 times the formation's radius if that is larger."""
    radius = float(np.hypot(*(formation.targets - formation.targets.mean(axis=0)).T).max())
    return max(1.0, 1.5 * radius)


def start_separation(formation: Formation, separation_m: float | None = None) -> tuple[float, float, float]:
    """The random-start box's half-width, the separation (m) between random start positions and the least spacing
    (m) of a line: ``1.5 delta`` and none for the paper's point robots, else ``separation_m`` for both (robots with
    bodies, :attr:`simfleet.batch.spec.BatchSpec.start_separation`), the box widened until they fit."""
    half = box_half_width(formation)
    if separation_m is None:
        return half, 1.5 * formation.delta, 0.0
    return max(half, BODY_BOX_FACTOR * separation_m * np.sqrt(formation.n_agents)), separation_m, separation_m


def start_pose(kind: StartKind, formation: Formation, seed: np.uint64, separation_m: float | None = None) -> FloatArray:
    """One trial's start poses (N, 3) of kind ``kind``, drawn from ``seed`` only."""
    out = np.empty((formation.n_agents, 3))
    _fill_start(kind, formation.n_agents, *start_separation(formation, separation_m), int(seed), out)
    return out


def _fill_start(kind: StartKind, n: int, s: float, sep: float, min_spacing: float, seed: int, out: FloatArray) -> None:
    """Write the start poses (N, 3) of ``seed`` into ``out``: ``s`` (m) the box half-width, ``sep`` (m) the
    random start's separation, ``min_spacing`` (m) the least spacing of a line (robots with bodies)."""
    rng = np.random.default_rng(seed)
    if kind == "random":
        out[:, :2] = _separated_points(n, s, sep, rng)
        out[:, 2] = rng.uniform(-np.pi, np.pi, n)
        return
    if kind not in ("line", "shuffled-line"):
        raise ValueError(f"unknown start kind {kind!r}; known: {', '.join(START_KINDS)}")
    spacing = max(rng.uniform(*LINE_SPACING_M), min_spacing)
    angle = rng.uniform(-np.pi, np.pi)
    centre = rng.uniform(-0.5 * s, 0.5 * s, 2)
    along = (np.arange(n) - 0.5 * (n - 1)) * spacing
    direction = np.array([np.cos(angle), np.sin(angle)])
    pts = centre + along[:, None] * direction
    if kind == "shuffled-line":
        pts = pts[rng.permutation(n)]
    out[:, :2] = pts
    out[:, 2] = angle


def _separated_points(n: int, half: float, sep: float, rng: np.random.Generator) -> list[tuple[float, float]]:
    """``n`` points uniform in ``[-half, half]^2``, each redrawn until farther than ``sep`` from those before."""
    pts: list[tuple[float, float]] = []
    sep2 = sep * sep
    for _ in range(1000):
        # Python floats: the same arithmetic as numpy's on pairs, without its per-call cost
        for x, y in rng.uniform(-half, half, (4 * n, 2)).tolist():
            for px, py in pts:
                dx, dy = px - x, py - y
                if dx * dx + dy * dy <= sep2:
                    break
            else:
                pts.append((x, y))
                if len(pts) == n:
                    return pts
    raise ValueError(f"cannot place {n} agents {sep:g} m apart in a box of half-width {half:g} m")


def start_poses(
    kind: StartKind, formation: Formation, seeds: NDArray[np.uint64], separation_m: float | None = None
) -> FloatArray:
    """Start poses (T, N, 3) for every seed: trial ``k``'s is :func:`start_pose` of ``seeds[k]``, exactly."""
    out = np.empty((len(seeds), formation.n_agents, 3))
    half, sep, min_spacing = start_separation(formation, separation_m)
    if kind == "random":
        _random_starts(formation.n_agents, half, sep, seeds, out)
        return out
    for k, s in enumerate(seeds.tolist()):
        _fill_start(kind, formation.n_agents, half, sep, min_spacing, s, out[k])
    return out


def _random_starts(n: int, half: float, sep: float, seeds: NDArray[np.uint64], out: FloatArray) -> None:
    """:func:`_fill_start`'s random starts of many trials at once: each trial's generator draws what it draws alone
    (its blocks of candidates, then the headings), and the candidates are judged for every trial together, in
    the order one trial judges them (numpy over the trials instead of Python per trial)."""
    rngs = [np.random.default_rng(s) for s in seeds.tolist()]
    pts = np.full((len(rngs), n, 2), np.nan)  # NaN rows: not placed yet (never "near")
    count = np.zeros(len(rngs), dtype=np.int64)
    todo = np.arange(len(rngs))
    sep2 = sep * sep
    for _ in range(1000):
        if not todo.size:
            break
        draws = np.stack([rngs[k].uniform(-half, half, (4 * n, 2)) for k in todo.tolist()]).reshape(-1, 4 * n, 2)
        placed = pts[todo]
        got = count[todo]
        rows = np.arange(todo.size)
        for c in range(4 * n):
            cand = draws[:, c, :]
            d = placed - cand[:, None, :]
            with np.errstate(invalid="ignore"):
                near = (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] <= sep2).any(axis=1)
            take = (got < n) & ~near
            placed[rows[take], got[take]] = cand[take]
            got += take
        pts[todo], count[todo] = placed, got
        todo = todo[got < n]
    if todo.size:
        raise ValueError(f"cannot place {n} agents {sep:g} m apart in a box of half-width {half:g} m")
    out[:, :, :2] = pts
    for k, rng in enumerate(rngs):
        out[k, :, 2] = rng.uniform(-np.pi, np.pi, n)


def shape_targets(kind: ShapeKind, n: int, spacing: float = 0.5) -> FloatArray:
    """``n`` target points (m) about ``spacing`` apart: a ``grid``, a ``disk`` (sunflower), a ``letter`` outline."""
    if n < 3:
        raise ValueError(f"a formation needs at least 3 agents, got {n}")
    if kind == "grid":
        cols = int(np.ceil(np.sqrt(n)))
        pts = np.array([(i % cols, i // cols) for i in range(n)], dtype=float) * spacing
        pts[:, 0] += 0.5 * spacing * (np.arange(n) // cols % 2)
    elif kind == "disk":
        k = np.arange(n) + 0.5
        r = np.sqrt(k / n)
        th = k * np.pi * (3.0 - np.sqrt(5.0))
        radius = spacing * np.sqrt(n / np.pi) * 1.05
        pts = radius * np.column_stack((r * np.cos(th), r * np.sin(th)))
    elif kind == "letter":
        pts = _outline_points(_LETTER_T, n)
        pts *= spacing / _min_distance(pts)
    else:
        raise ValueError(f"unknown shape {kind!r}; known: {', '.join(SHAPE_KINDS)}")
    return np.asarray(pts - pts.mean(axis=0))


_LETTER_T = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0], [2.0, 3.0], [2.0, 4.0], [-1.0, 4.0], [-1.0, 3.0], [0.0, 3.0]])
"""The outline of a capital T (anticlockwise), in units of its stem's width."""


def _outline_points(poly: FloatArray, n: int) -> FloatArray:
    """``n`` points evenly spaced along the closed polyline ``poly``, starting at its first vertex."""
    seg = np.roll(poly, -1, axis=0) - poly
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate(([0.0], np.cumsum(lengths)))
    s = np.arange(n) * cum[-1] / n
    idx = np.searchsorted(cum, s, side="right") - 1
    frac = (s - cum[idx]) / lengths[idx]
    return np.asarray(poly[idx] + frac[:, None] * seg[idx])


def _min_distance(pts: FloatArray) -> float:
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1)) + np.eye(len(pts)) * 1e12
    return float(d.min())
