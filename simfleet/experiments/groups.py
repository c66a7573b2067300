"""Experiments at scale: groups of batch trials, one record per finished trial, appended as chunks finish.

An experiment folder holds ``experiment.json`` (what was asked), ``trials.jsonl`` (one line per finished
trial, appended chunk by chunk, so an interrupted run loses at most the chunk in flight and a rerun resumes),
``trials.csv`` and ``results.json`` (rates with 95% Wilson intervals, convergence-time quantiles), plots, and
for Monte-Carlo runs ``failed/*.yaml``: failed trials as scenario files that ``triform sim`` replays.

Success means the right shape in the right order without reflection: ``agent.metrics.shape_error`` below the
tolerance at the end and staying there from the convergence time on (sampled every ``sample_every`` steps).
Outcomes are ``simfleet.sim.summary.classify``'s. A collision is any pair (connected or not) closer than delta
at an output step; a run is stuck when it did not converge and its agents had all but stopped (every speed
below ``STUCK_SPEED_M_S``), unsettled when it did not converge and was still moving at the end. The clearance
fields are ``simfleet.sim.summary.clearance_metrics``': the smallest distance minus clearance over all pairs and
output steps (below clearance when negative) and the pairs whose bodies overlapped; with the safety filter on
(``BatchSpec.safety``, the default) the records also count its active and infeasible agent-steps and its
deadlock escapes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from agent.baseline import relabel_batch
from agent.errors import ConfigError
from agent.files import dumps_strict, write_json
from agent.formation import Formation
from agent.metrics import area_errors, convergence_time, distance_errors, reflected, shape_error
from simfleet.batch import status as batch_status
from simfleet.batch.run import BatchRun, run_batch
from simfleet.batch.spec import BatchSpec
from simfleet.world.scenario import Outcome
from simfleet.world.starts import StartKind, start_poses, trial_seeds

if TYPE_CHECKING:
    from simfleet.batch.cluster import Cluster

_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
"""libyaml's emitter when PyYAML has it (the same YAML, tens of times faster than the pure-Python one)."""
STUCK_SPEED_M_S = 1e-3
CHUNK_TRIALS = 4096
"""Trials run (and appended) together; an interrupted run loses at most one chunk per group."""
Z95 = 1.959963984540054


class TrialRecord(BaseModel):
    """One finished trial: the summary contract's fields (``shared/contracts/summary.schema.md``) and more."""

    model_config = ConfigDict(extra="forbid")
    group: str
    trial: int
    seed: int
    scenario: str
    method: str
    robot_model: str
    start: str
    loss: float = 0.0
    latency_s: float = 0.0
    noise_m: float = 0.0
    outcome: Outcome
    success: bool
    converged: bool
    convergence_time_s: float | None
    final_shape_error: float
    max_distance_error: float
    max_area_error: float
    min_pair_distance: float
    collided: bool
    reflected: bool
    stuck: bool
    left_domain: bool
    status: str
    left_at_s: float | None
    substeps: int
    relabelings: int
    final_speed: float
    safety: bool = False
    """Whether the safety filter ran."""
    min_clearance_margin_m: float | None = None
    """Smallest distance minus clearance (m) over all pairs, connected or not, and output steps."""
    below_clearance: bool = False
    footprint_overlaps: int = 0
    """Pairs whose bodies overlapped at some output step."""
    safety_active_steps: int = 0
    safety_infeasible_steps: int = 0
    deadlock_escapes: int = 0
    duration_s: float
    final_positions: list[list[float]]
    wall_s: float
    """This trial's share of its chunk's wall time (s)."""
    cpu_s: float


@dataclass(frozen=True)
class Group:
    """Trials under one setting: a batch spec, a start kind, and the labels its records carry."""

    name: str
    spec: BatchSpec
    start: StartKind


def wilson(k: int, n: int) -> dict[str, float]:
    """Rate ``k / n`` with its 95% Wilson score interval."""
    if n == 0:
        return {"k": 0, "n": 0, "rate": math.nan, "lo": math.nan, "hi": math.nan}
    p = k / n
    den = 1.0 + Z95 * Z95 / n
    centre = (p + Z95 * Z95 / (2 * n)) / den
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95 * Z95 / (4 * n * n)) / den
    return {"k": k, "n": n, "rate": p, "lo": min(p, max(0.0, centre - half)), "hi": max(p, min(1.0, centre + half))}


def classify_batch(
    final: np.ndarray, formation: Formation, tol: float, converged: np.ndarray, left: np.ndarray
) -> list[Outcome]:
    """:func:`simfleet.sim.summary.classify`'s outcome for many fleets at once (final points (T, N, 2)).

    The same tests in the same order, on ``agent.metrics`` functions vectorised over trials.
    """
    targets = formation.targets
    slot_of = relabel_batch(final, targets)
    agent_in = np.empty_like(slot_of)
    np.put_along_axis(agent_in, slot_of, np.arange(slot_of.shape[1])[None, :], axis=1)
    unordered = shape_error(np.take_along_axis(final, agent_in[..., None], axis=1), targets)
    mirror_fits = np.asarray(reflected(final, targets), dtype=bool) & (
        shape_error(final, targets * np.array([1.0, -1.0])) < tol
    )
    folded = distance_errors(final, formation).max(axis=-1) < tol
    out: list[Outcome] = []
    for i in range(len(final)):
        if left[i]:
            out.append("left_domain")
        elif converged[i]:
            out.append("formed")
        elif mirror_fits[i]:
            out.append("reflected")
        elif unordered[i] < tol:
            out.append("out_of_order")
        elif folded[i]:
            out.append("folded")
        else:
            out.append("not_formed")
    return out


def records_of(
    group: Group, run: BatchRun, trials: Iterable[int], seeds: Iterable[int], wall_s: float, cpu_s: float
) -> list[TrialRecord]:
    """A record per trial of a finished batch (metrics from ``agent.metrics``, outcome from ``classify``).

    Each column becomes Python values once (``tolist``), not element by element."""
    spec = run.spec
    f = spec.formation
    tol = spec.shape_tol
    final = run.final_points
    n = len(final)
    d_err = distance_errors(final, f).max(axis=-1).tolist()
    a_err = area_errors(final, f).max(axis=-1).tolist() if f.triplets.size else [0.0] * n
    left_mask = run.status != batch_status.OK
    lefts = left_mask.tolist()
    t_convs = [None if lefts[i] else convergence_time(run.t, run.shape_error[i], tol) for i in range(n)]
    convs = np.array([t is not None for t in t_convs])
    outcomes = classify_batch(final, f, tol, convs, left_mask)
    shape_final = run.shape_error[:, -1].tolist()
    min_pair = run.min_pair_distance.tolist()
    collided = (run.min_pair_distance < f.delta).tolist()
    status = [batch_status.STATUS_NAMES.get(s, str(s)) for s in run.status.astype(np.int64).tolist()]
    left_at = run.left_at_s.tolist()
    substeps = run.substeps.astype(np.int64).tolist()
    relabelings = run.relabelings.astype(np.int64).tolist()
    speed = run.final_speed.tolist()
    margin = run.min_clearance_margin.tolist()
    overlaps = run.footprint_overlaps.astype(np.int64).tolist()
    active = run.safety_active_steps.astype(np.int64).tolist()
    infeasible = run.safety_infeasible_steps.astype(np.int64).tolist()
    escapes = run.deadlock_escapes.astype(np.int64).tolist()
    positions = final.tolist()
    duration = float(run.t[-1])
    net = spec.network
    out = []
    for i, (t, s) in enumerate(zip(trials, seeds, strict=True)):
        left = lefts[i]
        t_conv = t_convs[i]
        converged = t_conv is not None
        outcome = outcomes[i]
        out.append(
            TrialRecord(
                group=group.name,
                trial=int(t),
                seed=int(s),
                scenario=f"{f.name}-{group.start}-trial{int(t)}",
                method=spec.method,
                robot_model=spec.robot.model,
                start=group.start,
                loss=net.loss,
                latency_s=net.latency_s,
                noise_m=net.noise_m,
                outcome=outcome,
                success=outcome == "formed",
                converged=converged,
                convergence_time_s=t_conv,
                final_shape_error=shape_final[i],
                max_distance_error=d_err[i],
                max_area_error=a_err[i],
                min_pair_distance=min_pair[i],
                collided=collided[i],
                reflected=outcome == "reflected",
                stuck=not converged and not left and speed[i] < STUCK_SPEED_M_S,
                left_domain=left,
                status=status[i],
                left_at_s=None if not left else left_at[i],
                substeps=substeps[i],
                relabelings=relabelings[i],
                final_speed=speed[i],
                safety=spec.safety.enabled,
                min_clearance_margin_m=margin[i],
                below_clearance=margin[i] < 0.0,
                footprint_overlaps=overlaps[i],
                safety_active_steps=active[i],
                safety_infeasible_steps=infeasible[i],
                deadlock_escapes=escapes[i],
                duration_s=duration,
                final_positions=positions[i],
                wall_s=wall_s / n,
                cpu_s=cpu_s / n,
            )
        )
    return out


def load_records(path: Path) -> list[TrialRecord]:
    """Every valid line of ``trials.jsonl``; a line cut short by an interrupted write is skipped."""
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            out.append(TrialRecord.model_validate_json(line))
        except ValidationError:
            continue
    return out


def check_experiment(out: Path, meta: dict[str, Any], fresh: bool) -> None:
    """Start or resume the experiment in ``out``: refuse to mix it with a different one."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "experiment.json"
    if fresh:
        for name in ("trials.jsonl", "trials.csv", "results.json"):
            (out / name).unlink(missing_ok=True)
        for f in (out / "failed").glob("*.yaml") if (out / "failed").is_dir() else []:
            f.unlink()
    meta = json.loads(dumps_strict(meta))
    if not fresh and path.is_file():
        old = json.loads(path.read_text())
        free = ("trials", "command")
        diff = sorted(k for k in set(old) | set(meta) if k not in free and old.get(k) != meta.get(k))
        if diff:
            raise ConfigError(
                str(path),
                [f"holds a different experiment ({', '.join(diff)} differ); give another --out, or --fresh to restart"],
            )
    write_json(path, meta)


def _append_lines(path: Path, lines: list[str]) -> None:
    """Append lines, first ending a line an interrupted write may have left unfinished."""
    with path.open("ab") as fh:
        if fh.tell() > 0:
            with path.open("rb") as rd:
                rd.seek(-1, 2)
                if rd.read(1) != b"\n":
                    fh.write(b"\n")
        fh.write("".join(line + "\n" for line in lines).encode())
        fh.flush()


def run_groups(
    out: Path,
    groups: list[Group],
    trials: int,
    seed: int,
    *,
    progress: Callable[[int], None] | None = None,
    on_chunk: Callable[[Group, list[TrialRecord], np.ndarray], None] | None = None,
    chunk: int = CHUNK_TRIALS,
    workers: int | None = None,
    cluster: Cluster | None = None,
    meanwhile: Callable[[], None] | None = None,
) -> list[TrialRecord]:
    """Run trials ``0..trials-1`` of every group, skipping those already in ``out/trials.jsonl``.

    Each chunk's records are appended (and flushed) as soon as it finishes (while the next chunk runs, and before
    an interruption propagates). ``progress`` gets trial-steps, ``on_chunk`` each chunk's records with their start
    poses; with ``cluster`` the trials run on that Dask cluster (the same records but for their wall and CPU
    times); ``meanwhile`` is called once, while the first chunk runs (:func:`simfleet.batch.run.run_batch`).
    Returns every record of these groups, in order.
    """
    out.mkdir(parents=True, exist_ok=True)
    path = out / "trials.jsonl"
    names = {g.name for g in groups}
    keep = {(r.group, r.trial): r for r in load_records(path) if r.group in names and r.trial < trials}
    done = set(keep)
    work: list[tuple[Group, np.ndarray]] = []
    for g in groups:
        todo = np.array([t for t in range(trials) if (g.name, t) not in done], dtype=np.int64)
        if progress is not None:
            progress((trials - len(todo)) * g.spec.n_steps)
        work += [(g, todo[lo : lo + chunk]) for lo in range(0, len(todo), chunk)]

    def starts(k: int) -> tuple[np.ndarray, np.ndarray] | None:
        if k >= len(work):
            return None
        g, idx = work[k]
        seeds = trial_seeds(seed, idx)
        return seeds, start_poses(g.start, g.spec.formation, seeds, g.spec.start_separation)

    finished: list[tuple[int, BatchRun, np.ndarray, np.ndarray, float, float]] = []

    def finish() -> None:
        """The records of the chunk run last, appended (in chunk order)."""
        while finished:
            k, run, seeds, poses, wall, cpu = finished.pop(0)
            g, idx = work[k]
            recs = records_of(g, run, idx.tolist(), seeds.tolist(), wall, cpu)
            _append_lines(path, [r.model_dump_json() for r in recs])
            keep.update(((r.group, r.trial), r) for r in recs)
            if on_chunk is not None:
                on_chunk(g, recs, poses)

    # While a chunk's batch runs in the worker processes, this process would only wait: it makes the last
    # chunk's records and the next chunk's starts meanwhile (and ``meanwhile``'s work, once).
    once = [meanwhile] if meanwhile is not None else []
    side_cpu, last_done = [0.0], [0.0]
    upcoming = starts(0)
    try:
        for k in range(len(work)):
            assert upcoming is not None
            seeds, poses = upcoming

            side_cpu[0] = last_done[0] = 0.0

            def side(k: int = k) -> None:
                nonlocal upcoming
                c = time.thread_time()
                finish()
                upcoming = starts(k + 1)
                while once:
                    once.pop()()
                side_cpu[0] = time.thread_time() - c

            def ticked(steps: int) -> None:
                last_done[0] = time.perf_counter()
                if progress is not None:
                    progress(steps)

            w0, c0 = time.perf_counter(), time.process_time()
            run = run_batch(work[k][0].spec, poses, seeds, workers=workers, progress=ticked, cluster=cluster,
                            meanwhile=side)  # fmt: skip
            # the batch's own time: until its last trials were done, without the side work of this process
            wall = (last_done[0] or time.perf_counter()) - w0
            finished.append((k, run, seeds, poses, wall, time.process_time() - c0 - side_cpu[0]))
    finally:
        finish()
    order = {g.name: n for n, g in enumerate(groups)}
    return sorted(keep.values(), key=lambda r: (order[r.group], r.trial))


def summarize_group(recs: list[TrialRecord], spec: BatchSpec) -> dict[str, Any]:
    """Rates (with 95% intervals), outcome counts, convergence-time quantiles and cost of one group's records."""
    n = len(recs)

    def rate(pred: Callable[[TrialRecord], bool]) -> dict[str, float]:
        return wilson(sum(1 for r in recs if pred(r)), n)

    times = np.array([r.convergence_time_s for r in recs if r.success and r.convergence_time_s is not None])
    outcomes = sorted({r.outcome for r in recs})
    agent_steps = n * spec.formation.n_agents * spec.n_steps
    margins = [r.min_clearance_margin_m for r in recs if r.min_clearance_margin_m is not None]
    wall = float(sum(r.wall_s for r in recs))
    cpu = float(sum(r.cpu_s for r in recs))
    return {
        "trials": n,
        "success": rate(lambda r: r.success),
        "outcomes": {o: rate(lambda r, o=o: r.outcome == o) for o in outcomes},  # type: ignore[misc]
        "reflected": rate(lambda r: r.reflected),
        "collided": rate(lambda r: r.collided),
        "stuck": rate(lambda r: r.stuck),
        "unsettled": rate(lambda r: not r.converged and not r.stuck and not r.left_domain),
        "left_domain": rate(lambda r: r.left_domain),
        "convergence_time_s": (
            {q: float(np.quantile(times, float(q[1:]) / 100)) for q in ("p10", "p25", "p50", "p75", "p90")}
            | {"mean": float(times.mean()), "max": float(times.max())}
            if times.size
            else None
        ),
        "min_pair_distance_m": float(min(r.min_pair_distance for r in recs)) if recs else None,
        "below_clearance": rate(lambda r: r.below_clearance),
        "footprint_overlap": rate(lambda r: r.footprint_overlaps > 0),
        "min_clearance_margin_m": min(margins) if margins else None,
        "safety_active_share": sum(r.safety_active_steps for r in recs) / agent_steps if agent_steps else None,
        "safety_infeasible_steps": sum(r.safety_infeasible_steps for r in recs),
        "deadlock_escapes": sum(r.deadlock_escapes for r in recs),
        "wall_s": wall,
        "cpu_s": cpu,
        "agent_steps": agent_steps,
        "agent_steps_per_s": agent_steps / wall if wall > 0 else None,
        "cpu_ns_per_agent_step": 1e9 * cpu / agent_steps if agent_steps else None,
    }


CSV_FIELDS = [
    k for k in TrialRecord.model_fields if k not in ("final_positions", "scenario", "duration_s", "wall_s", "cpu_s")
]


def _csv_rows(recs: Iterable[TrialRecord]) -> Iterable[list[Any]]:
    for r in recs:
        yield ["" if v is None else v for v in (getattr(r, k) for k in CSV_FIELDS)]


def write_csv(path: Path, recs: list[TrialRecord]) -> None:
    """One row per trial (positions left out; they are in ``trials.jsonl``)."""
    import csv

    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_FIELDS)
        w.writerows(_csv_rows(recs))


class CsvStream:
    """``trials.csv`` (:func:`write_csv`'s rows) written chunk by chunk as :func:`run_groups` finishes them, into a
    ``.part`` file that :meth:`close` keeps when it holds exactly the run's records in their order (a fresh run),
    else replaces by :func:`write_csv` of them (a resumed one)."""

    def __init__(self, path: Path) -> None:
        import csv

        self.path = path
        self.part = path.with_name(path.name + ".part")
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = self.part.open("w", newline="")
        self._w = csv.writer(self._fh)
        self._w.writerow(CSV_FIELDS)
        self._keys: list[tuple[str, int]] = []

    def add(self, recs: list[TrialRecord]) -> None:
        self._w.writerows(_csv_rows(recs))
        self._keys += [(r.group, r.trial) for r in recs]

    def close(self, recs: list[TrialRecord] | None) -> None:
        """Finish with the run's records (``None``: the run failed; the part file is dropped)."""
        self._fh.close()
        if recs is not None and self._keys == [(r.group, r.trial) for r in recs]:
            self.part.replace(self.path)
            return
        self.part.unlink()
        if recs is not None:
            write_csv(self.path, recs)


def failure_scenario(group: Group, rec: TrialRecord, pose: np.ndarray) -> dict[str, Any]:
    """A scenario mapping (the ``triform sim`` format) that replays one failed trial from its exact start."""
    spec = group.spec
    f: Formation = spec.formation
    robot: dict[str, Any] = {"model": spec.robot.model}
    if spec.unicycle:
        robot |= {"L": spec.robot.L, "v_max": spec.robot.v_max, "w_max": spec.robot.w_max}
        robot = {k: v for k, v in robot.items() if v is not None}
    robot |= {k: v for k, v in (("turtlebot3", spec.robot.turtlebot3), ("footprint_m", spec.robot.footprint_m)) if v}
    return {
        "name": f"{f.name}-{rec.method}-{rec.start}-trial{rec.trial}",
        "description": (
            f"Failed trial {rec.trial} (seed {rec.seed}) of a Monte-Carlo run: {rec.outcome} in the batch simulator "
            f"(order-{spec.order} substeps); start drawn by simfleet.world.starts ({rec.start})."
        ),
        "formation": f.to_spec(),
        "method": rec.method,
        "robot": robot,
        "start": {"positions": pose[:, :2].tolist(), "headings": pose[:, 2].tolist()},
        "duration": spec.duration,
        "dt": spec.dt,
        "shape_tolerance": spec.shape_tol,
        "safety": spec.safety.model_dump(),
        "expect": {rec.method: rec.outcome},
    }


def save_failures(folder: Path, group: Group, recs: list[TrialRecord], poses: np.ndarray, limit: int) -> int:
    """Write up to ``limit`` failed trials of ``group`` (in total, counting earlier chunks) as scenario files."""
    folder.mkdir(parents=True, exist_ok=True)
    prefix = group.name.replace("/", "_")
    have = len(list(folder.glob(f"{prefix}-trial*.yaml")))
    written = 0
    for rec, pose in zip(recs, poses, strict=True):
        if rec.success or have + written >= limit:
            continue
        path = folder / f"{prefix}-trial{rec.trial:05d}.yaml"
        path.write_text(yaml.dump(failure_scenario(group, rec, pose), Dumper=_DUMPER, sort_keys=False))
        written += 1
    return written
