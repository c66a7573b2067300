"""Test-run policy shared by the whole suite."""

from __future__ import annotations

import sys
from pathlib import Path

_NUMPY_BEFORE = "numpy" in sys.modules
import pytest  # noqa: E402

import triform  # noqa: E402, F401  (pins numpy's CPU kernels, before anything here imports numpy)

REALTIME_DIRS = ("simfleet/launch", "simfleet/standins", "deploy", "bridge")
"""Folders whose tests run fleets, routers and robot links as real processes against the wall clock."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``--dist loadgroup``) every test that runs real processes against the wall clock goes
    to one worker, one after another, so two fleets never compete for the cores; the rest spread over the others."""
    root = Path(__file__).parent
    for item in items:
        rel = Path(item.path).resolve().relative_to(root).as_posix()
        if item.get_closest_marker("multiprocess") or rel.startswith(REALTIME_DIRS):
            item.add_marker(pytest.mark.xdist_group("realtime"))


def pytest_report_header() -> str:
    import os

    pin = os.environ.get("NPY_DISABLE_CPU_FEATURES", "")
    late = " (too late in this process: numpy was imported before tests/conftest.py)" if _NUMPY_BEFORE else ""
    return f"numpy CPU kernels: NPY_DISABLE_CPU_FEATURES={pin!r}{late}"
