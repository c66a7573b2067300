"""Compiling the batch kernels: `triform experiment warmup` readies every one; a run that has to compile says so."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from simfleet.batch.kernels.layout import _cache_folder
from simfleet.batch.warm import ENTRY_POINTS

REPO = Path(__file__).resolve().parents[3]
TRIFORM = [sys.executable, "-m", "triform"]


def _run(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*TRIFORM, *args], capture_output=True, text=True, timeout=600, cwd=cwd, check=False)


def test_warmup_readies_every_kernel_and_says_where_each_came_from() -> None:
    done = _run("experiment", "warmup")
    assert done.returncode == 0, done.stderr
    for name, _ in ENTRY_POINTS:
        assert f"{name}: " in done.stdout
    assert f"{len(ENTRY_POINTS)} batch kernels ready" in done.stdout
    again = _run("experiment", "warmup")
    assert again.returncode == 0, again.stderr
    assert "compiling" not in again.stderr
    assert f"0 compiled, {len(ENTRY_POINTS)} from the cache" in again.stdout


def test_a_run_that_must_compile_a_kernel_says_so_with_its_time(tmp_path: Path) -> None:
    """Drop one kernel (the smallest, ``close_field``) from numba's cache: the next experiment compiles it first and
    reports the kernel and the time it took on stderr; its results are written as ever."""
    folder = _cache_folder()
    assert folder is not None
    assert _run("experiment", "warmup").returncode == 0
    for f in folder.glob("field.close_field-*.nbi"):
        f.unlink()
    done = _run("experiment", "montecarlo", "hexagon", "--trials", "4", "--duration", "0.1", "--method", "proposed",
                "--out", str(tmp_path / "mc"))  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "compiling the batch kernels (1 of" in done.stderr
    assert "close_field in" in done.stderr
    assert "batch kernels compiled in" in done.stderr
    assert (tmp_path / "mc" / "results.json").is_file()


def test_the_cache_stamp_covers_every_source_the_kernels_compile() -> None:
    """numba's cache checks a kernel's own file only: a change to any kernel module, or to an ``agent`` module whose
    functions they compile, must change the stamp that drops the cached kernels."""
    import importlib
    import inspect
    import pkgutil
    import types

    import simfleet.batch.kernels as kernels
    from simfleet.batch.kernels.layout import stamp_sources

    covered = {p.resolve() for p in stamp_sources()}
    used: set[Path] = set()
    for info in pkgutil.iter_modules(kernels.__path__):
        mod = importlib.import_module(f"{kernels.__name__}.{info.name}")
        used.add(Path(str(mod.__file__)).resolve())
        for value in vars(mod).values():
            value = getattr(value, "py_func", value)  # a numba dispatcher's Python function
            if isinstance(value, types.ModuleType):
                name = value.__name__
            elif inspect.isfunction(value):
                name = value.__module__
            else:
                continue
            if name.split(".")[0] in ("agent", "simfleet"):
                used.add(Path(str(importlib.import_module(name).__file__)).resolve())
    assert Path(str(kernels.__file__)).resolve() in covered
    assert used <= covered, sorted(str(p) for p in used - covered)
