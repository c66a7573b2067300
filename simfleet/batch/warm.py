"""Compiling the batch kernels ahead of use, and saying so.

The kernels are numba functions cached on disk (``cache=True``, in ``simfleet/batch/kernels/__pycache__``). Every
batch, whatever its settings (method, robot, network model, safety filter), hands them arrays and scalars of the
same types, so each entry point called from Python has one compiled version: :data:`ENTRY_POINTS`. Compiling them
takes about a minute of CPU; the first :func:`simfleet.batch.run.run_batch` of a process calls :func:`ensure_compiled`
before it forks its workers, so they are compiled once (not once per worker) and the run says so on stderr, a line
per kernel with its time. ``triform experiment warmup`` does the same ahead of any run. Workers forked ahead of the
batch (:func:`simfleet.batch.run.prestart`) load the kernels themselves when the cache holds them all, and leave a
cold cache to that one compilation.
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from simfleet.batch.kernels import field as kn
from simfleet.batch.kernels import layout
from simfleet.batch.kernels import metrics as km
from simfleet.batch.kernels import step as ks

ENTRY_POINTS: tuple[tuple[str, Any], ...] = (
    ("handle", layout._new_handle),
    ("prepare", ks.prepare),
    ("advance", ks.advance),
    ("open_field", kn.open_field),
    ("close_field", kn.close_field),
    ("shape_errors", km.shape_errors),
)
"""The kernels called from Python, in the order a batch first calls them (each compiles the functions it calls)."""


@dataclass(frozen=True)
class KernelStatus:
    name: str
    compiled: bool
    """Whether this process compiled it (else it was loaded from numba's cache, or was already in memory)."""
    seconds: float


def _in_cache(dispatcher: Any) -> bool:
    """Whether numba's cache holds a version of ``dispatcher`` compiled from its current source."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except (AttributeError, OSError, EOFError, ValueError):
        return False


def missing() -> list[str]:
    """The entry points neither in memory nor in the cache: what the next batch would compile."""
    return [name for name, d in ENTRY_POINTS if not d.signatures and not _in_cache(d)]


def to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


_done = False


def ensure_compiled(report: Callable[[str], None] | None = to_stderr) -> list[KernelStatus]:
    """Load or compile every entry point on a tiny batch; ``report`` gets a line per kernel compiled, then the total.

    Returns each kernel's status (empty once this process has done it)."""
    global _done
    if _done:
        return []
    from agent.formation import build_formation
    from agent.safetyspec import SafetySpec
    from simfleet.batch.engine import BatchSpec, kernel_batch

    todo = set(missing())
    say = report if todo and report is not None else None
    if say is not None:
        say(f"compiling the batch kernels ({len(todo)} of {len(ENTRY_POINTS)} not in numba's cache at "
            f"{layout._cache_folder()}); about a minute, once per machine and change of the sources they compile "
            "(simfleet/batch/kernels, agent/law.py, kinematics.py, safety.py, elementwise.py, metrics.py, "
            "predict.py)")  # fmt: skip
    f = build_formation(  # its one triplet given: no Delaunay triangulation, so no scipy.spatial to import
        {
            "name": "warmup",
            "agents": 3,
            "targets": [[0.0, 0.0], [1.0, 0.0], [0.5, 0.8]],
            "triplets": [{"nodes": [0, 1, 2]}],
        },
        "<warmup>",
    )
    spec = BatchSpec(formation=f, duration=0.01, safety=SafetySpec(enabled=True))
    pose = np.array([[[0.0, 0.0, 0.0], [1.2, 0.0, 0.0], [0.5, 1.0, 0.0]]] * 2)
    batch = kernel_batch(spec, pose, None, 2)
    out: list[KernelStatus] = []
    handle: Any = None
    m = 0
    total = time.perf_counter()
    for i, (name, _) in enumerate(ENTRY_POINTS, 1):
        t0 = time.perf_counter()
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            if name == "handle":
                handle = layout.handle(batch)
            elif name == "prepare":
                ks.prepare(handle)
            elif name == "advance":
                ks.advance(handle, 0)
            elif name == "open_field":
                m = kn.open_field(handle)
            elif name == "close_field":
                kn.close_field(handle, m)
            else:
                q = np.ascontiguousarray(f.targets - f.targets.mean(axis=0))
                ids = np.tile(np.arange(3, dtype=np.int64), (2, 1))
                km.shape_errors(batch.state.agents, 2, q[:, 0].copy(), q[:, 1].copy(), ids, np.empty(2))
        dt = time.perf_counter() - t0
        out.append(KernelStatus(name, name in todo, dt))
        if say is not None and name in todo:
            say(f"  compiled batch kernel {i}/{len(ENTRY_POINTS)} {name} in {dt:.1f} s")
    if say is not None:
        say(f"batch kernels compiled in {time.perf_counter() - total:.1f} s")
    _done = True
    # the loaded kernels live as long as the process: no full collection need traverse them again (collected
    # first, so that only what is alive is set aside, in a program that calls this as a library too)
    gc.collect()
    gc.freeze()
    return out
