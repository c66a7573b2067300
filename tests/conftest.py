"""Test-run policy shared by the whole suite."""

from __future__ import annotations

from pathlib import Path

import pytest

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
