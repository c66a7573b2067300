"""``triform formation tune``: a formation's triplets, extra edges and gains chosen for its basin of attraction.

The target shape stays; what the law is given to reach it changes. Candidates, each a valid formation file:

- triplets: the file's own, a Delaunay triangulation of the targets, or every triangle of the edge set
  (``all``: more area constraints, each fixing the same orientation; at most :data:`MAX_ALL_TRIANGLES`);
- edges: the triplets' sides (``sides``), plus every pair whose target distance is at most
  :data:`NEAR_FACTOR` times the longest side (``near``), or every pair (``all``); each edge's ``k`` is solved
  from its target distance, so the shape is the same;
- gains: the area gain and the edges' ``alpha`` scaled by the factors given.

Each candidate is scored by the batch simulator (the safety filter as the spec says, on by default) on the
same random starts: success means formed within the time bound (the run's duration). The search is
coordinate-wise (structure at the file's gains, then gains on the best structure), then the file and the best
candidate are measured again on fresh starts, many more of them; the tuned file is written only if it is not
worse there. Ties go to the simpler candidate (fewer edges, then fewer triplets, then the earlier one).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from agent.errors import ConfigError, FormationError
from agent.formation import Formation, build_formation, delaunay_triplets
from agent.law import signed_area
from simfleet.batch.run import run_batch
from simfleet.batch.spec import BatchSpec
from simfleet.experiments.groups import Group, records_of, wilson
from simfleet.world.scenario import RobotSpec
from simfleet.world.starts import StartKind, start_poses, trial_seeds

if TYPE_CHECKING:
    from simfleet.batch.cluster import Cluster

NEAR_FACTOR = 1.5
"""``near`` edges: pairs at most this many times the longest triplet side apart in the target shape."""
MAX_ALL_TRIANGLES = 400
"""``all`` triplets only while the edge set has at most this many triangles (the law's cost grows with them)."""
TRIPLET_CHOICES = ("given", "delaunay", "all")
EDGE_CHOICES = ("sides", "near", "all")
FINAL_SEED_OFFSET = 1_000_003
"""The final measurement's seeds are shifted by this from the search's, so it is judged on fresh starts."""


@dataclass(frozen=True)
class Candidate:
    """One way to ask for the same shape."""

    triplets: str
    edges: str
    gain_scale: float
    formation: Formation

    @property
    def label(self) -> str:
        return f"triplets {self.triplets}, edges {self.edges}, gains x{self.gain_scale:g}"

    @property
    def size(self) -> tuple[int, int]:
        return len(self.formation.edges), len(self.formation.triplets)


@dataclass(frozen=True)
class Score:
    """A candidate's results on ``n`` random starts within the time bound."""

    success: int
    n: int
    median_t_s: float
    """Median convergence time (s) of the successful trials (NaN if none)."""
    overlaps: int
    """Trials in which two agents came closer than ``delta`` at an output step."""

    @property
    def rate(self) -> float:
        return self.success / self.n if self.n else math.nan

    def key(self) -> tuple[float, float]:
        return (self.rate, -self.median_t_s if math.isfinite(self.median_t_s) else -math.inf)


@dataclass(frozen=True)
class TuneResult:
    before: Candidate
    after: Candidate
    before_final: Score
    after_final: Score
    searched: list[tuple[Candidate, Score]]
    improved: bool


def _triangles(n: int, pairs: set[tuple[int, int]], targets: np.ndarray) -> list[tuple[int, int, int]]:
    out = []
    for a, b, c in itertools.combinations(range(n), 3):
        if (a, b) in pairs and (b, c) in pairs and (a, c) in pairs:
            z = float(signed_area(targets[a] - targets[b], targets[a] - targets[c]))
            if abs(z) > 1e-9:
                out.append((a, b, c))
    return out


def _pair(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a < b else (b, a)


def candidate(base: Formation, triplets: str, edges: str, gain_scale: float) -> Candidate | None:
    """The candidate of these choices, or ``None`` when the choice does not apply (too many triangles, slivers)."""
    t = base.targets
    n = base.n_agents
    tris: list[tuple[int, int, int]]
    if triplets == "given":
        tris = [(int(a), int(b), int(c)) for a, b, c in base.triplets.tolist()]
    elif triplets == "delaunay":
        try:
            tris = delaunay_triplets(t)
        except ValueError:
            return None
    else:
        tris = []
    sides = {_pair(tri[a], tri[(a + 1) % 3]) for tri in tris for a in range(3)}
    if triplets == "given":
        sides |= {_pair(int(a), int(b)) for a, b in base.edges.tolist()}
    d = np.hypot(t[:, None, 0] - t[None, :, 0], t[:, None, 1] - t[None, :, 1])
    if edges == "all":
        pairs = {(a, b) for a, b in itertools.combinations(range(n), 2)}
    elif edges == "near":
        ref = sides or {_pair(int(a), int(b)) for a, b in base.edges.tolist()}
        longest = max(d[a, b] for a, b in ref)
        pairs = sides | {(a, b) for a, b in itertools.combinations(range(n), 2) if d[a, b] <= NEAR_FACTOR * longest}
    else:
        pairs = set(sides)
    if triplets == "all":
        pairs = pairs or {_pair(int(a), int(b)) for a, b in base.edges.tolist()}
        tris = _triangles(n, pairs, t)
        if not tris or len(tris) > MAX_ALL_TRIANGLES:
            return None
    alpha = base.edge_alpha.mean() * gain_scale
    area_gain = base.tri_gain.mean() * gain_scale
    spec: dict[str, Any] = {
        "name": base.name,
        "agents": n,
        "delta": base.delta,
        "alpha": float(alpha),
        "area_gain": float(area_gain),
        "edges": [{"pair": [a, b], "distance": float(d[a, b])} for a, b in sorted(pairs)],
        "triplets": [
            {"nodes": list(tri), "area": float(signed_area(t[tri[0]] - t[tri[1]], t[tri[0]] - t[tri[2]]))}
            for tri in tris
        ],
        "targets": t.tolist(),
    }
    try:
        f = build_formation(spec, base.source)
    except FormationError:
        return None
    return Candidate(triplets, edges, gain_scale, f)


def given(base: Formation) -> Candidate:
    return Candidate("given", "given", 1.0, base)


@dataclass(frozen=True)
class Setup:
    """How candidates are measured: the batch simulator's settings and the starts."""

    robot: RobotSpec
    time_bound_s: float
    dt: float = 0.01
    start: StartKind = "random"
    seed: int = 0
    workers: int | None = None
    spec_options: dict[str, Any] | None = None
    """Further ``BatchSpec`` fields (e.g. the safety filter's settings)."""
    cluster: Cluster | None = None
    """An open Dask cluster that runs the trials (:mod:`simfleet.batch.cluster`), else this machine."""

    def spec(self, f: Formation) -> BatchSpec:
        return BatchSpec(
            formation=f,
            method="proposed",
            robot=self.robot,
            dt=self.dt,
            duration=self.time_bound_s,
            **(self.spec_options or {}),
        )


def evaluate(
    c: Candidate, setup: Setup, trials: int, seed: int, progress: Callable[[int], None] | None = None
) -> Score:
    """Success of ``c`` from ``trials`` starts of ``setup.start`` (trial seeds from ``seed``)."""
    spec = setup.spec(c.formation)
    idx = np.arange(trials, dtype=np.int64)
    seeds = trial_seeds(seed, idx)
    poses = start_poses(setup.start, c.formation, seeds, spec.start_separation)
    run = run_batch(spec, poses, seeds, workers=setup.workers, progress=progress, cluster=setup.cluster)
    recs = records_of(Group("tune", spec, setup.start), run, idx.tolist(), seeds.tolist(), 0.0, 0.0)
    times = [r.convergence_time_s for r in recs if r.success and r.convergence_time_s is not None]
    return Score(
        success=sum(r.success for r in recs),
        n=len(recs),
        median_t_s=float(np.median(times)) if times else math.nan,
        overlaps=sum(r.collided for r in recs),
    )


def _best(scored: list[tuple[Candidate, Score]]) -> tuple[Candidate, Score]:
    return max(scored, key=lambda cs: (cs[1].key(), tuple(-x for x in cs[0].size)))


def tune(
    base: Formation,
    setup: Setup,
    trials: int,
    final_trials: int,
    gain_scales: Sequence[float] = (0.5, 2.0, 4.0),
    progress: Callable[[int], None] | None = None,
    steps_total: Callable[[int], None] | None = None,
) -> TuneResult:
    """Search the candidates of ``base`` (``trials`` starts each), then measure ``base`` and the best again.

    ``steps_total`` is told the trial-steps the whole search will take (for a progress bar), ``progress``
    each chunk's.
    """
    structures = [
        c
        for tr, ed in itertools.product(TRIPLET_CHOICES, EDGE_CHOICES)
        if (c := candidate(base, tr, ed, 1.0)) is not None
    ]
    n_steps = setup.spec(base).n_steps
    if steps_total is not None:
        steps_total(n_steps * (trials * (1 + len(structures) + len(gain_scales)) + 2 * final_trials))
    scored = [(given(base), evaluate(given(base), setup, trials, setup.seed, progress))]
    scored += [(c, evaluate(c, setup, trials, setup.seed, progress)) for c in structures]
    best, _ = _best(scored)
    gained = [c for g in gain_scales if (c := candidate(best.formation, "given", "sides", g)) is not None]
    gained = [replace(c, triplets=best.triplets, edges=best.edges) for c in gained]
    scored += [(c, evaluate(c, setup, trials, setup.seed, progress)) for c in gained]
    best, _ = _best(scored)
    seed = setup.seed + FINAL_SEED_OFFSET
    before = evaluate(given(base), setup, final_trials, seed, progress)
    after = evaluate(best, setup, final_trials, seed, progress) if best.formation is not base else before
    improved = after.key() > before.key()
    return TuneResult(
        given(base), best if improved else given(base), before, after if improved else before, scored, improved
    )


def table_rows(res: TuneResult) -> list[tuple[str, str, str, str, str, str]]:
    """The before/after rows: what, edges, triplets, success (95% interval), median time, overlap trials."""
    out = []
    for what, c, s in (("before", res.before, res.before_final), ("after", res.after, res.after_final)):
        w = wilson(s.success, s.n)
        out.append(
            (
                f"{what}: {c.label}",
                str(c.size[0]),
                str(c.size[1]),
                f"{100 * w['rate']:.1f}% [{100 * w['lo']:.1f}, {100 * w['hi']:.1f}] of {s.n}",
                "-" if not math.isfinite(s.median_t_s) else f"{s.median_t_s:.1f}",
                str(s.overlaps),
            )
        )
    return out


def write_tuned(res: TuneResult, out: Path, command: str, setup: Setup) -> None:
    """The tuned formation file, its before/after table as a comment heading it."""
    header = [
        f"# {res.before.formation.name}, tuned for its basin: {command}",
        f"# success = formed within {setup.time_bound_s:g} s from {setup.start} starts "
        f"({setup.robot.model}{'' if setup.robot.footprint is None else ', ' + setup.robot.describe_body()}); "
        "measured on fresh starts:",
    ]
    header += [f"#   {r[0]}: {r[1]} edges, {r[2]} triplets, success {r[3]}, median {r[4]} s" for r in table_rows(res)]
    if not res.improved:
        header.append("#   no candidate did better: this is the file's own formation")
    spec = {**res.after.formation.to_spec(), "name": out.stem}
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("\n".join(header) + "\n" + yaml.safe_dump(spec, sort_keys=False, default_flow_style=None))
    except OSError as exc:
        raise ConfigError(str(out), [f"cannot write the tuned formation: {exc.strerror or exc}"]) from None
