"""Running a batch to the end: chunks of trials on a pool of threads, shape errors sampled on the way.

One worker per core (a process, or a thread: the kernels and numpy release the GIL) runs its own chunk of
trials start to end; a chunk is small enough for its state to stay in the core's cache. Metrics come from
``agent.metrics``, vectorised over trials.
"""

from __future__ import annotations

import atexit
import multiprocessing
import os
import threading
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from agent.types import FloatArray, IntArray
from simfleet.batch.spec import DEFAULT_BLOCK, BatchSpec, check_starts

if TYPE_CHECKING:
    from simfleet.batch.cluster import Cluster

DEFAULT_CHUNK = 1024
"""Trials one thread runs start to end; their state (about 1 kB per agent) stays in the core's cache."""
MIN_SPLIT_TRIALS = 128
"""Fewest trials a chunk is cut down to so that every worker gets some (below, one process runs them all)."""
DEFAULT_SAMPLE_EVERY = 10
"""Output steps between shape-error samples (0.1 s at the default step): the convergence-time resolution."""


@dataclass
class BatchRun:
    """A finished batch: shape errors sampled on the way and each trial's end state, in trial order."""

    spec: BatchSpec
    t: FloatArray
    """Sample times (s), shape (S,)."""
    shape_error: FloatArray
    """(trials, S) in m: :func:`agent.metrics.shape_error` at each sample time."""
    final_points: FloatArray
    final_pose: FloatArray
    status: IntArray
    """``kernels_step.OK`` or why the trial was frozen (``kernels_step.STATUS_NAMES``)."""
    left_at_s: FloatArray
    """Time (s) at which a frozen trial left the domain; NaN for the others."""
    substeps: IntArray
    min_pair_distance: FloatArray
    """Smallest distance (m) between any two agents, connected or not, over the output steps."""
    final_speed: FloatArray
    relabelings: IntArray
    min_clearance_margin: FloatArray
    """Smallest distance minus clearance (m) over all pairs and output steps (``BatchSpec.clearance``)."""
    footprint_overlaps: IntArray
    """Pairs whose bodies overlapped at some output step (``BatchSpec.overlap_m``)."""
    safety_active_steps: IntArray
    """Agent-steps in which the safety filter changed a nominal velocity (0 with it off)."""
    safety_infeasible_steps: IntArray
    """Agent-steps in which the filter's constraints could not all be met."""
    deadlock_escapes: IntArray
    trajectory: FloatArray | None = None
    """(S, trials, N, 2) control points at the sample times, when recorded."""


class StoppedError(Exception):
    """Raised in worker threads to stop them when another chunk failed or the user pressed Ctrl-C."""


def run_chunk(
    spec: BatchSpec,
    start_pose: FloatArray,
    seeds: NDArray[np.uint64] | None = None,
    *,
    sample_every: int = DEFAULT_SAMPLE_EVERY,
    record: bool = False,
    block: int = DEFAULT_BLOCK,
    tick: Callable[[int], None] | None = None,
    stop: threading.Event | None = None,
    trial_offset: int = 0,
) -> BatchRun:
    """One :class:`simfleet.batch.engine.BatchSim` from start to ``spec.duration`` on the calling thread."""
    from simfleet.batch.engine import BatchSim

    sim = BatchSim(spec, start_pose, seeds, block=block, trial_offset=trial_offset)
    n_steps = spec.n_steps
    times = [0.0]
    errs = [sim.shape_error()]
    traj = [sim.points] if record else []
    for k in range(n_steps):
        if stop is not None and stop.is_set():
            raise StoppedError
        sim.step()
        if (k + 1) % sample_every == 0 or k + 1 == n_steps:
            times.append((k + 1) * spec.dt)
            errs.append(sim.shape_error())
            if record:
                traj.append(sim.points)
        if tick is not None:
            tick(sim.n_trials)
    left = sim.left_at_step
    return BatchRun(
        spec=spec,
        t=np.asarray(times),
        shape_error=np.stack(errs, axis=1),
        final_points=sim.points,
        final_pose=sim.pose,
        status=sim.status,
        left_at_s=np.where(left >= 0, left * spec.dt, np.nan),
        substeps=sim.substeps,
        min_pair_distance=sim.min_pair_distance,
        final_speed=sim.speed,
        relabelings=sim.relabelings.copy(),
        min_clearance_margin=sim.min_clearance_margin,
        footprint_overlaps=sim.footprint_overlaps,
        safety_active_steps=sim.safety_active_steps,
        safety_infeasible_steps=sim.safety_infeasible_steps,
        deadlock_escapes=sim.deadlock_escapes,
        trajectory=np.stack(traj) if record else None,
    )


def concat_runs(parts: list[BatchRun]) -> BatchRun:
    """Runs of the same spec (and sample times) one after the other, as one run."""
    if len(parts) == 1:
        return parts[0]
    traj = None
    if all(p.trajectory is not None for p in parts):
        traj = np.concatenate([p.trajectory for p in parts if p.trajectory is not None], axis=1)
    return BatchRun(
        spec=parts[0].spec,
        t=parts[0].t,
        shape_error=np.concatenate([p.shape_error for p in parts]),
        final_points=np.concatenate([p.final_points for p in parts]),
        final_pose=np.concatenate([p.final_pose for p in parts]),
        status=np.concatenate([p.status for p in parts]),
        left_at_s=np.concatenate([p.left_at_s for p in parts]),
        substeps=np.concatenate([p.substeps for p in parts]),
        min_pair_distance=np.concatenate([p.min_pair_distance for p in parts]),
        final_speed=np.concatenate([p.final_speed for p in parts]),
        relabelings=np.concatenate([p.relabelings for p in parts]),
        min_clearance_margin=np.concatenate([p.min_clearance_margin for p in parts]),
        footprint_overlaps=np.concatenate([p.footprint_overlaps for p in parts]),
        safety_active_steps=np.concatenate([p.safety_active_steps for p in parts]),
        safety_infeasible_steps=np.concatenate([p.safety_infeasible_steps for p in parts]),
        deadlock_escapes=np.concatenate([p.deadlock_escapes for p in parts]),
        trajectory=traj,
    )


def default_workers() -> int:
    """Workers for :func:`run_batch`: ``NUMBA_NUM_THREADS`` if set, else the CPUs this process may run on (numba's
    own default, read without importing numba)."""
    env = os.environ.get("NUMBA_NUM_THREADS", "").strip()
    if env.isdigit():
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


_POOL: ProcessPoolExecutor | None = None
_POOL_WORKERS = 0
_POOL_WARM: list[Future[bool]] = []
"""The pool's warm-up tasks (:func:`prestart`): ``True`` once a worker has loaded every kernel from the cache."""


def _process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of worker processes, kept for the next batch. Forked, so nothing of the main module is rerun; they only
    run :func:`run_chunk` (forked after the kernels were loaded here, they have them; forked by :func:`prestart`,
    they load them themselves)."""
    global _POOL, _POOL_WORKERS
    if _POOL is None or workers != _POOL_WORKERS:
        shutdown_pool()
        _POOL = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"))
        _POOL_WORKERS = workers
    return _POOL


def _chunks(n: int, want: int, chunk: int, share: bool) -> tuple[list[int], int]:
    """The bounds of :func:`run_batch`'s chunks of ``n`` trials and how many workers run them."""
    if share and want > 1 and n >= 2 * MIN_SPLIT_TRIALS:
        # fewer trials than a chunk per worker: share them out, so that a sweep's or a search's 1000-trial
        # groups use every core too (each trial's result does not depend on the trials beside it)
        chunk = min(chunk, max(MIN_SPLIT_TRIALS, -(-n // want)))
    bounds = [*range(0, n, max(1, chunk)), n]
    return bounds, max(1, min(want, len(bounds) - 1))


def will_fork(trials: int, workers: int | None = None, chunk: int = DEFAULT_CHUNK) -> bool:
    """Whether :func:`run_batch` of ``trials`` trials (no cluster, ``processes=None``) runs them in worker
    processes."""
    bounds, w = _chunks(trials, workers or default_workers(), chunk, share=True)
    return w > 1 and len(bounds) - 1 >= 2


def _warm_worker() -> bool:
    """In a worker: load every kernel if numba's cache holds them all (``False``, compiling nothing, if not: the
    first batch then compiles them once, in the parent, saying so)."""
    from simfleet.batch.warm import ensure_compiled, missing

    if missing():
        return False
    ensure_compiled(report=None)
    return True


def prestart(trials: int, workers: int | None = None) -> bool:
    """Fork the worker processes of a batch of ``trials`` now, each loading the kernels from numba's cache, so that
    they do it while this process goes on with its own start (its imports, the formation, the starts); returns
    whether it did (only where :func:`run_batch` would fork them, see :func:`will_fork`).

    Call it before this process starts threads of its own (a fork copies only the calling thread). A process that
    only hands its trials to such workers never imports numba.
    """
    w = workers or default_workers()
    if _POOL is not None or not will_fork(trials, w):
        return False
    pool = _process_pool(w)
    _POOL_WARM[:] = [pool.submit(_warm_worker) for _ in range(w)]
    return True


def _kernels_here(use_processes: bool, pool_workers: int) -> None:
    """Load (or compile, saying so) the kernels in this process, unless the batch runs in worker processes that
    :func:`prestart` readied: then only wait for them."""
    if use_processes and _POOL is not None and pool_workers == _POOL_WORKERS and _POOL_WARM:
        if all(f.result() for f in _POOL_WARM):
            return
        # the cache was cold: compile here once; the workers, forked before, load from the cache at their first chunk
        _POOL_WARM.clear()
    from simfleet.batch.warm import ensure_compiled

    ensure_compiled()


def shutdown_pool(terminate: bool = False) -> None:
    """End the worker processes (also done at exit); ``terminate`` stops them mid-chunk (after Ctrl-C)."""
    global _POOL
    if _POOL is None:
        return
    pool, _POOL = _POOL, None
    _POOL_WARM.clear()
    if terminate:
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
    pool.shutdown(wait=True, cancel_futures=True)


atexit.register(shutdown_pool)


def _chunk_in_worker(
    spec: BatchSpec, pose: FloatArray, seeds: NDArray[np.uint64] | None, sample_every: int, record: bool, block: int,
    offset: int,
) -> BatchRun:  # fmt: skip
    from simfleet.batch.warm import ensure_compiled

    # a cluster's worker, or one that prestart forked: the kernels from its cache (compiled if none)
    ensure_compiled(report=None)
    return run_chunk(spec, pose, seeds, sample_every=sample_every, record=record, block=block, trial_offset=offset)


def _ticker(tick: Callable[[int], None], k: int) -> Callable[[Future[BatchRun]], None]:
    def done(f: Future[BatchRun]) -> None:
        if not f.cancelled() and f.exception() is None:
            tick(k)

    return done


def run_batch(
    spec: BatchSpec,
    start_pose: FloatArray,
    seeds: NDArray[np.uint64] | None = None,
    *,
    sample_every: int = DEFAULT_SAMPLE_EVERY,
    record: bool = False,
    block: int = DEFAULT_BLOCK,
    chunk: int = DEFAULT_CHUNK,
    workers: int | None = None,
    processes: bool | None = None,
    progress: Callable[[int], None] | None = None,
    cluster: Cluster | None = None,
    meanwhile: Callable[[], None] | None = None,
) -> BatchRun:
    """Run every trial for ``spec.duration``; shape errors sampled every ``sample_every`` steps (and at the end).

    Chunks of ``chunk`` trials (fewer when that leaves a worker idle, down to ``MIN_SPLIT_TRIALS``) are run start
    to end by ``workers`` workers: processes when there are at least
    two chunks (``processes=None``), threads if ``processes=False``; with ``cluster``, the chunks are tasks of that
    Dask cluster (:mod:`simfleet.batch.cluster`; the same results, trial for trial). Threads share the GIL between the
    compiled calls of every step, which on this machine costs most of the second core; processes do not.
    ``progress`` receives trial-steps as they are done (threads: every step; processes: per finished chunk).
    The kernels are compiled (or loaded) first, in this process, saying so on stderr when they are compiled
    (:func:`simfleet.batch.warm.ensure_compiled`), unless worker processes that :func:`prestart` forked have loaded
    them already.
    On Ctrl-C or an error in one chunk the others stop, then the exception propagates. ``meanwhile`` is called in
    this process once: while worker processes run the chunks (this process would only wait), else after the run.
    """
    pose = np.asarray(start_pose, dtype=np.float64)
    if pose.ndim == 3 and pose.shape[1:] == (spec.formation.n_agents, 3):
        check_starts(spec.points_of(pose), spec.formation)
    n = len(pose)
    bounds, w = _chunks(n, workers or default_workers(), chunk, share=cluster is None)
    n_chunks = len(bounds) - 1
    use_processes = cluster is None and w > 1 and (processes if processes is not None else n_chunks >= 2)
    _kernels_here(use_processes, w)
    stop = threading.Event()
    lock = threading.Lock()

    def tick(k: int) -> None:
        if progress is not None:
            with lock:
                progress(k)

    def part(i: int) -> tuple[slice, NDArray[np.uint64] | None]:
        sl = slice(bounds[i], bounds[i + 1])
        return sl, None if seeds is None else seeds[sl]

    def one(i: int) -> BatchRun:
        sl, sd = part(i)
        return run_chunk(spec, pose[sl], sd, sample_every=sample_every, record=record, block=block, tick=tick,
                         stop=stop, trial_offset=bounds[i])  # fmt: skip

    if cluster is not None:
        calls = [(spec, pose[sl], sd, sample_every, record, block, bounds[i]) for i in range(n_chunks)
                 for sl, sd in [part(i)]]  # fmt: skip
        done: dict[int, BatchRun] = {}
        for i, run in cluster.run(_chunk_in_worker, calls):
            done[i] = run
            tick((bounds[i + 1] - bounds[i]) * spec.n_steps)
        return _then(concat_runs([done[i] for i in range(n_chunks)]), meanwhile)
    if w == 1:
        return _then(concat_runs([one(i) for i in range(n_chunks)]), meanwhile)
    if use_processes:
        pool = _process_pool(w)
        futures = []
        for i in range(n_chunks):
            sl, sd = part(i)
            fut = pool.submit(_chunk_in_worker, spec, pose[sl], sd, sample_every, record, block, bounds[i])
            fut.add_done_callback(_ticker(tick, (bounds[i + 1] - bounds[i]) * spec.n_steps))
            futures.append(fut)
        try:
            if meanwhile is not None:
                meanwhile()
            return concat_runs([f.result() for f in futures])
        except BaseException:
            for f in futures:
                f.cancel()
            shutdown_pool(terminate=True)
            raise
    with ThreadPoolExecutor(max_workers=w) as tpool:
        tfutures = [tpool.submit(one, i) for i in range(n_chunks)]
        try:
            parts = [f.result() for f in tfutures]
        except BaseException:
            stop.set()
            for f in tfutures:
                f.cancel()
            raise
    return _then(concat_runs(parts), meanwhile)


def _then(run: BatchRun, meanwhile: Callable[[], None] | None) -> BatchRun:
    if meanwhile is not None:
        meanwhile()
    return run
