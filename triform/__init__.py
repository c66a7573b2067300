"""triform: decentralized multi-robot formation control."""

from __future__ import annotations

import os

__version__ = "0.1.0"


def numpy_cpu_pin() -> str | None:
    """The numpy dispatch targets to turn off so that every x86-64 machine computes the same bits (``None``: numpy
    is not installed).

    numpy picks its elementwise kernels by CPU: with AVX-512 its ``sinh``, ``exp``, ``arctan2`` and others are Intel's
    SVML (within 4 ULP), without it the C library's. The law's barrier is a ``sinh``, so the same run differs in its
    last bits between two machines, and a run that is chaotic somewhere (a relabeling, a near-tie) differs more;
    stored results (the golden files) could then only be checked on the kind of CPU that made them. AVX2 is on
    every machine this runs on; turning the AVX-512 targets off makes the others compute as it does. The names are
    numpy's own, which changed in 2.4.
    """
    from importlib.metadata import PackageNotFoundError, version

    try:
        major, minor = (int(p) for p in version("numpy").split(".")[:2])
    except (PackageNotFoundError, ValueError):
        return None
    if (major, minor) >= (2, 4):
        return "X86_V4 AVX512_ICL AVX512_SPR"
    return "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL"


# Before anything imports numpy (every entry point imports this package first); a value already set is kept.
if "NPY_DISABLE_CPU_FEATURES" not in os.environ and (_pin := numpy_cpu_pin()) is not None:
    os.environ["NPY_DISABLE_CPU_FEATURES"] = _pin
