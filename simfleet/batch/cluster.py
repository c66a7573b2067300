"""Batch chunks on a Dask distributed cluster: ``--cluster ADDRESS`` (a running scheduler) or ``--cluster local``.

A chunk is :func:`simfleet.batch.run.run_chunk` of some trials, a pure function of the spec, the trials' start
poses, their seeds and their index (``trial_offset``), so a chunk gives the same result on any worker as in this
process, provided the worker computes the same bits: the same numpy, numba and CPU dispatch (``import triform``
pins numpy's, see :func:`triform.numpy_cpu_pin`). :class:`Cluster` checks that on every worker when it connects
and refuses a worker that differs, naming it; ``triform experiment worker ADDRESS`` starts a worker that matches.

``local`` starts a cluster of this machine's processes (one single-threaded worker per core, listening on loopback
only) for as long as the :class:`Cluster` is open: the same path as a remote cluster, for tests and for a check.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from types import TracebackType
from typing import Any

from agent.errors import ConfigError

LOCAL = "local"
"""``--cluster local``: a cluster of this machine's processes, started and ended with the :class:`Cluster`."""
CONNECT_TIMEOUT_S = 10.0
"""How long connecting to a scheduler may take before the run is refused."""
SOURCE = "--cluster"


def numerics() -> dict[str, str]:
    """What decides a batch's bits in this process: numpy's and numba's versions and numpy's disabled CPU targets."""
    import numba
    import numpy as np

    return {
        "numpy": np.__version__,
        "numba": numba.__version__,
        "NPY_DISABLE_CPU_FEATURES": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
        "python": ".".join(map(str, sys.version_info[:2])),
    }


def require_distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise ConfigError(SOURCE, ["needs Dask distributed: pip install 'triform[cluster]'"]) from None
    return distributed


class Cluster:
    """An open connection to a Dask scheduler (``address``) or a local cluster (:data:`LOCAL`); a context manager.

    ``local_workers``: workers of a local cluster (default: the CPU count), each one process with one thread;
    ``timeout_s``: how long reaching the scheduler, and its first worker, may take."""

    def __init__(self, address: str, *, local_workers: int | None = None, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        self.address = address
        self.local_workers = local_workers
        self.timeout_s = timeout_s
        self._client: Any = None
        self._local: Any = None

    def __enter__(self) -> Cluster:
        distributed = require_distributed()
        try:
            if self.address == LOCAL:
                self._local = distributed.LocalCluster(
                    n_workers=self.local_workers or os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    worker_dashboard_address=None,
                )
                self._client = distributed.Client(self._local, timeout=self.timeout_s)
            else:
                self._client = distributed.Client(self.address, timeout=self.timeout_s)
        except (OSError, TimeoutError, ValueError) as exc:
            self.__exit__(None, None, None)
            raise ConfigError(SOURCE, [f"cannot reach the Dask scheduler at {self.address}: {exc}"]) from None
        try:
            self.check_workers()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._local is not None:
            self._local.close()
            self._local = None

    @property
    def client(self) -> Any:
        if self._client is None:
            raise RuntimeError("the cluster is not open")
        return self._client

    @property
    def workers(self) -> int:
        """Worker threads of the cluster now."""
        return sum(w["nthreads"] for w in self.client.scheduler_info()["workers"].values()) or 1

    def check_workers(self) -> None:
        """Refuse a cluster with no workers, or one whose workers would compute other bits than this process."""
        try:
            self.client.wait_for_workers(1, timeout=self.timeout_s)
        except TimeoutError:
            raise ConfigError(SOURCE, [f"the Dask scheduler at {self.address} has no workers (waited "
                                       f"{self.timeout_s:g} s): start some with: triform experiment worker "
                                       f"{self.address}"]) from None  # fmt: skip
        here = numerics()
        problems = []
        for worker, theirs in sorted(self.client.run(numerics).items()):
            diff = [f"{k} {theirs.get(k)!r} (here {v!r})" for k, v in here.items() if theirs.get(k) != v]
            if diff:
                problems.append(f"worker {worker} would compute other bits: {', '.join(diff)}; "
                                f"start workers with: triform experiment worker {self.address}")  # fmt: skip
        if problems:
            raise ConfigError(SOURCE, problems)

    def run(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]]) -> Iterator[tuple[int, Any]]:
        """``fn(*call)`` for every call on the cluster's workers; yields ``(index, result)`` as each finishes.

        When the caller stops early (an error, Ctrl-C) the calls not finished are cancelled."""
        distributed = require_distributed()
        futures = [self.client.submit(fn, *call, pure=False) for call in calls]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in distributed.as_completed(futures):
                yield index[fut.key], fut.result()
        finally:
            self.client.cancel([f for f in futures if not f.done()])


def worker_command(address: str, workers: int, nthreads: int = 1) -> list[str]:
    """The command of ``triform experiment worker``: Dask's worker, started from a process that pinned numpy."""
    return [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", str(workers),
            "--nthreads", str(nthreads), "--no-dashboard"]  # fmt: skip


@contextmanager
def open_cluster(address: str | None, *, local_workers: int | None = None) -> Iterator[Cluster | None]:
    """The :class:`Cluster` at ``address`` while the block runs, or ``None`` (this machine's own pool) without one."""
    if address is None:
        yield None
        return
    with Cluster(address, local_workers=local_workers) as cluster:
        yield cluster
