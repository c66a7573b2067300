"""The law's ``sinh`` (``agent.law.pair_sinh``, plain arithmetic) against the C library's: accuracy and speed.

1. Accuracy in ulp against the 80-bit ``sinhl`` (numpy's ``longdouble``), on the same mix of arguments as
   ``tests/agent/test_law.py``: max and mean for the law's and for ``np.sinh``, and how often the two differ.
2. ns per element over an array (90,000 arguments a hexagon's pairs see), in numpy and compiled (numba), and
   us per call on the three neighbours an agent of the runtime evaluates each step (in numpy, and on Python
   floats as the agent now runs it).

    .venv/bin/python bench/bench_sinh.py --out docs/performance/bench-sinh.json
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_batch import compiled_law_sinh, compiled_libm_sinh
from bench_law import best_of, write_result

import simfleet.batch.kernels.layout  # noqa: F401  (the compiled form of the law's scalar-or-array helpers)
from agent import law


def arguments() -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.concatenate([
        rng.uniform(-1.0, 1.0, 200_000),
        rng.uniform(-0.35, 0.35, 100_000),
        rng.uniform(-40.0, 40.0, 200_000),
        np.copysign(10.0 ** rng.uniform(-300.0, np.log10(law.SINH_CAP_X), 200_000), rng.uniform(-1, 1, 200_000)),
    ])  # fmt: skip


def ulps(got: np.ndarray, x: np.ndarray) -> np.ndarray:
    ref = np.sinh(x.astype(np.longdouble))
    return np.asarray(np.abs(got.astype(np.longdouble) - ref) / np.spacing(np.abs(ref.astype(np.float64))))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    load_before = os.getloadavg()[0]
    x = arguments()
    mine, lib = law.sinh(x), np.sinh(x)
    e_mine, e_lib = ulps(mine, x), ulps(lib, x)
    accuracy = {
        "arguments": int(x.size),
        "law_max_ulp": float(e_mine.max()),
        "law_mean_ulp": float(e_mine.mean()),
        "c_library_max_ulp": float(e_lib.max()),
        "c_library_mean_ulp": float(e_lib.mean()),
        "share_differing_from_c_library": float(np.mean(mine != lib)),
    }
    a = accuracy
    print(f"accuracy against sinhl over {x.size} arguments: law max {a['law_max_ulp']:.2f} ulp, mean "
          f"{a['law_mean_ulp']:.3f}; C library max {a['c_library_max_ulp']:.2f}, mean {a['c_library_mean_ulp']:.3f}; "
          f"the two differ on {100 * a['share_differing_from_c_library']:.1f}% of them")  # fmt: skip
    big = (np.random.default_rng(1).uniform(0.3, 2.0, 90_000) - 0.2) / 0.1123
    out = np.empty_like(big)
    compiled_libm_sinh(big, out)
    compiled_law_sinh(big, out)
    if not np.array_equal(out, law.sinh(big)):
        raise SystemExit("the compiled law's sinh differs from numpy's evaluation of it")
    d3, k3 = np.array([0.45, 0.5, 0.8]), np.array([0.1123, 0.1123, 0.2])
    df, kf = d3.tolist(), k3.tolist()
    speed = {
        "numpy law, ns per element": 1e9 * best_of(lambda: law.sinh(big), 10) / big.size,
        "numpy np.sinh, ns per element": 1e9 * best_of(lambda: np.sinh(big), 10) / big.size,
        "compiled law, ns per element": 1e9 * best_of(lambda: compiled_law_sinh(big, out), 10) / big.size,
        "compiled C library, ns per element": 1e9 * best_of(lambda: compiled_libm_sinh(big, out), 10) / big.size,
        "numpy law, 3 neighbours, us per call": 1e6 * best_of(lambda: law.pair_sinh(d3, k3, 0.2), 2000),
        "numpy np.sinh, 3 neighbours, us per call": 1e6 * best_of(lambda: np.sinh((d3 - 0.2) / k3), 2000),
        "law on Python floats, 3 neighbours, us per call": 1e6
        * best_of(lambda: [law.pair_sinh(d, k, 0.2) for d, k in zip(df, kf, strict=True)], 2000),
    }
    for name, v in speed.items():
        print(f"{name:>48s}: {v:7.2f}")
    return write_result({"accuracy": accuracy, "speed": speed}, load_before, args.out)


if __name__ == "__main__":
    main()
