"""Many fleets at once (trials x agents arrays): the batch simulator, its compiled kernels, running it to the end,
on this machine or a Dask cluster."""

from __future__ import annotations

from typing import TYPE_CHECKING

from agent.lazy import lazy_exports

if TYPE_CHECKING:
    from simfleet.batch.cluster import Cluster
    from simfleet.batch.engine import BatchSim
    from simfleet.batch.run import BatchRun, run_batch
    from simfleet.batch.spec import BatchSpec, NetworkSpec

__all__ = ["BatchRun", "BatchSim", "BatchSpec", "Cluster", "NetworkSpec", "run_batch"]

__getattr__ = lazy_exports(
    __name__,
    {
        "Cluster": "simfleet.batch.cluster",
        "BatchSim": "simfleet.batch.engine",
        "BatchSpec": "simfleet.batch.spec",
        "NetworkSpec": "simfleet.batch.spec",
        "BatchRun": "simfleet.batch.run",
        "run_batch": "simfleet.batch.run",
    },
)
