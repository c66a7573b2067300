"""Running a batch in worker processes forked ahead of it (``prestart``): the same results, and a command's own
process that never loads the kernels."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agent.formation import load_formation
from simfleet.batch import run as batch_run
from simfleet.batch.spec import BatchSpec
from simfleet.world.starts import start_poses, trial_seeds

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(autouse=True)
def _no_worker_processes_left() -> Iterator[None]:
    yield
    batch_run.shutdown_pool()


def test_which_batches_fork_workers() -> None:
    assert not batch_run.will_fork(10_000, workers=1)
    assert not batch_run.will_fork(2 * batch_run.MIN_SPLIT_TRIALS - 1, workers=2)  # one chunk: run here
    assert batch_run.will_fork(2 * batch_run.MIN_SPLIT_TRIALS, workers=2)  # shared out, two chunks
    assert batch_run.will_fork(10_000, workers=2)


def test_workers_forked_ahead_of_the_batch_give_its_results() -> None:
    from simfleet.batch.warm import ensure_compiled

    ensure_compiled()  # the cache holds the kernels, so the workers load them (a cold cache is compiled here once)
    f = load_formation(ROOT / "configs" / "formations" / "hexagon.yaml")
    seeds = trial_seeds(3, np.arange(300))
    poses = start_poses("random", f, seeds)
    spec = BatchSpec(formation=f, duration=2.0)
    here = batch_run.run_batch(spec, poses, seeds, workers=1)
    assert batch_run.prestart(len(poses), workers=2)
    assert not batch_run.prestart(len(poses), workers=2)  # one pool
    ahead = batch_run.run_batch(spec, poses, seeds, workers=2)
    assert all(w.result() for w in batch_run._POOL_WARM)  # each worker loaded every kernel from the cache
    np.testing.assert_array_equal(ahead.final_pose, here.final_pose)
    np.testing.assert_array_equal(ahead.shape_error, here.shape_error)
    np.testing.assert_array_equal(ahead.status, here.status)


def _montecarlo(out: Path, *extra: str) -> str:
    """Run ``triform experiment montecarlo`` of 300 hexagon trials in a process of its own; what it prints last."""
    code = (
        "import sys, triform.cli\n"
        f"sys.argv = ['triform', 'experiment', 'montecarlo', 'hexagon', '--method', 'proposed', '--trials', '300',"
        f" '--duration', '1', '--fresh', '--out', {str(out)!r}, *{list(extra)!r}]\n"
        "try:\n    triform.cli.main()\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        "print('numba imported:', 'numba' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip().splitlines()[-1]


def _records(out: Path) -> list[dict[str, str]]:
    """The trials' records without their timings."""
    import csv

    with (out / "trials.csv").open() as fh:
        return [{k: v for k, v in row.items() if not k.endswith(("wall_s", "cpu_s"))} for row in csv.DictReader(fh)]


def test_a_command_whose_batch_runs_in_workers_never_imports_numba_itself(tmp_path: Path) -> None:
    """The command's process forks its workers first thing; they load the kernels from the cache themselves, and
    the records equal those of a run whose one worker is the command's process (which loads them itself)."""
    from simfleet.batch.warm import ensure_compiled

    ensure_compiled()  # the cache holds every kernel (a cold one would be compiled by the command's process)
    assert _montecarlo(tmp_path / "forked") == "numba imported: False"
    assert _montecarlo(tmp_path / "here", "--workers", "1") == "numba imported: True"
    forked, here = _records(tmp_path / "forked"), _records(tmp_path / "here")
    assert len(forked) == 300 and forked == here
