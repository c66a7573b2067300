"""Batches and experiments on a Dask cluster: a local cluster of two worker processes, and a scheduler with workers
started as a user would (real processes on loopback), give the local results trial for trial."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from agent.errors import ConfigError
from simfleet.batch.cluster import Cluster, numerics
from simfleet.batch.engine import BatchSpec
from simfleet.batch.run import BatchRun, run_batch
from simfleet.experiments.runs import load_named_formation
from simfleet.launch.processes import free_port, wait_port
from simfleet.world.starts import start_poses, trial_seeds

ROOT = Path(__file__).resolve().parents[3]
FIELDS = [k for k in BatchRun.__dataclass_fields__ if k not in ("spec", "trajectory")]


def hexagon_batch(trials: int) -> tuple[BatchSpec, np.ndarray, np.ndarray]:
    f = load_named_formation("hexagon")
    seeds = trial_seeds(3, np.arange(trials))
    return BatchSpec(formation=f, duration=4.0), start_poses("random", f, seeds), seeds


def assert_same_runs(a: BatchRun, b: BatchRun) -> None:
    for k in FIELDS:
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True), k


def test_a_local_cluster_of_two_workers_gives_the_local_batch_trial_for_trial() -> None:
    spec, poses, seeds = hexagon_batch(150)
    local = run_batch(spec, poses, seeds, chunk=40)
    ticks: list[int] = []
    with Cluster("local", local_workers=2) as cluster:
        assert cluster.workers == 2
        remote = run_batch(spec, poses, seeds, chunk=40, cluster=cluster, progress=ticks.append)
    assert_same_runs(local, remote)
    assert sum(ticks) == 150 * spec.n_steps and len(ticks) == 4  # one tick per chunk of 40, 40, 40, 30
    assert int(remote.safety_active_steps.sum()) > 0  # the filter ran on the workers


def triform(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "triform", *args], capture_output=True, text=True, timeout=240,
                          cwd=ROOT, env=env)  # fmt: skip


def records(folder: Path) -> dict[tuple[str, int], dict[str, object]]:
    out = {}
    for line in (folder / "trials.jsonl").read_text().splitlines():
        r = json.loads(line)
        r.pop("wall_s")
        r.pop("cpu_s")
        out[(r["group"], r["trial"])] = r
    return out


def test_montecarlo_on_a_cluster_resumes_locally_and_equals_the_local_run(tmp_path: Path) -> None:
    args = ["experiment", "montecarlo", "square", "--duration", "3", "--method", "proposed"]
    local, mixed = tmp_path / "local", tmp_path / "mixed"
    r = triform(*args, "--trials", "60", "--out", str(local))
    assert r.returncode == 0, r.stderr
    r = triform(*args, "--trials", "30", "--out", str(mixed), "--cluster", "local")
    assert r.returncode == 0, r.stderr
    assert len(records(mixed)) == 30
    r = triform(*args, "--trials", "60", "--out", str(mixed))  # resumes: runs trials 30..59 here
    assert r.returncode == 0, r.stderr
    assert records(mixed) == records(local)
    assert json.loads((mixed / "results.json").read_text())["groups"][0]["summary"]["trials"] == 60


@pytest.fixture
def scheduler(tmp_path: Path) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A Dask scheduler on a free loopback port, and a list for the workers a test starts; all ended after."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []
    log = (tmp_path / "scheduler.log").open("wb")
    procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                   "--port", str(port), "--no-dashboard"], stdout=log, stderr=log))  # fmt: skip
    try:
        assert wait_port("127.0.0.1", port, 120.0), "the scheduler did not listen"
        yield address, procs
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        log.close()


def test_workers_started_by_triform_match_and_a_plain_worker_that_computes_other_bits_is_refused(
    scheduler: tuple[str, list[subprocess.Popen[bytes]]], tmp_path: Path
) -> None:
    address, procs = scheduler
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    log = (tmp_path / "workers.log").open("wb")
    procs.append(subprocess.Popen([sys.executable, "-m", "triform", "experiment", "worker", address],
                                  stdout=log, stderr=log, env=env, cwd=ROOT))  # fmt: skip
    spec, poses, seeds = hexagon_batch(60)
    with Cluster(address, timeout_s=60) as cluster:
        remote = run_batch(spec, poses, seeds, chunk=25, cluster=cluster)
        worker_numerics = cluster.client.run(numerics)
    assert list(worker_numerics.values()) == [numerics()]
    assert_same_runs(run_batch(spec, poses, seeds, chunk=25), remote)

    # a worker started without triform's numpy pin (plain `dask worker`) would not give the same bits: refused
    plain = {k: v for k, v in env.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                   "--no-dashboard"], stdout=log, stderr=log, env=plain))  # fmt: skip
    import distributed

    with distributed.Client(address, timeout=30) as client:
        client.wait_for_workers(2, timeout=60)
    with pytest.raises(ConfigError) as err:
        Cluster(address).__enter__()
    problems = err.value.problems
    assert len(problems) == 1 and "would compute other bits: NPY_DISABLE_CPU_FEATURES ''" in problems[0]
    assert f"triform experiment worker {address}" in problems[0]


def test_an_unreachable_scheduler_or_one_without_workers_is_one_error_line(
    scheduler: tuple[str, list[subprocess.Popen[bytes]]], tmp_path: Path
) -> None:
    address, _ = scheduler
    with pytest.raises(ConfigError) as err:
        Cluster(address, timeout_s=5).__enter__()
    assert err.value.problems == [
        f"the Dask scheduler at {address} has no workers (waited 5 s): start some with: triform experiment worker "
        f"{address}"
    ]
    r = triform(
        "experiment", "montecarlo", "square", "--trials", "10", "--cluster", "nonsense::", "--out", str(tmp_path / "x")
    )
    assert not (tmp_path / "x").exists()
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        "error: --cluster: cannot reach the Dask scheduler at nonsense::: invalid address 'nonsense::'; maybe: ipv6 "
        "needs brackets like [::1]"
    ]
