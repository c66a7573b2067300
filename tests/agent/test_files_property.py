"""Property: any formation, scenario, fleet or inventory file is either read or refused with domain errors.

Hypothesis mutates the repository's own files (a value replaced by a hostile one, a key deleted or added, the
document replaced by another type) and writes them as YAML; loading each one must return, or raise a
``TriformError`` whose problems are one line each, and never take more than a few seconds. What the CLI does with
a file before running it is exactly this loading, so no traceback can reach a user from a file's content.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agent.errors import TriformError
from agent.fleetfile import load_fleet
from agent.formation import load_formation
from bridge.inventory import load_inventory
from simfleet.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES_PER_KIND = 1000
SECONDS_PER_FILE = 5.0

hostile_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, -1, 1, 3, 10_000, 2**31, 2**64]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 1e-300, 1e-9, 1e9, 0.0, -0.0, float("nan"), float("inf")]),
    st.text(max_size=20),
    st.sampled_from(["", "tb3_0", "../x", "/dev/null", "\u0000", "Twist", "ros2dds", "dds", "burger", "é" * 50]),
)
hostile_values = st.recursive(
    hostile_scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=6), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12,
)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:8]):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def mutated(draw: st.DrawFn, base: Any) -> Any:
    """``base`` with one to three mutations at random places."""
    doc = yaml.safe_load(yaml.safe_dump(base))
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        path = draw(st.sampled_from(paths))
        kind = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if not path:
            if kind == "replace":
                doc = draw(hostile_values)
            continue
        parent = doc
        for p in path[:-1]:
            parent = parent[p]
        last = path[-1]
        if kind == "replace":
            parent[last] = draw(hostile_values)
        elif kind == "delete":
            del parent[last]
        elif isinstance(parent, dict):
            parent[draw(st.text(max_size=8))] = draw(hostile_values)
        else:
            parent.append(draw(hostile_values))
    return doc


def _absolute(doc: dict[str, Any], field: str, base_dir: Path) -> dict[str, Any]:
    """Make a file's relative ``field`` path absolute, so its copy elsewhere still names the same file."""
    doc = dict(doc)
    if isinstance(doc.get(field), str):
        doc[field] = str((base_dir / doc[field]).resolve())
    return doc


def _load(path: Path) -> Any:
    return yaml.safe_load(path.read_text())


KINDS: dict[str, tuple[Any, Callable[[Path], object]]] = {
    "formation": (_load(ROOT / "configs/formations/hexagon.yaml"), load_formation),
    "scenario": (
        _absolute(
            _load(ROOT / "configs/scenarios/fig3-hexagon-scattered.yaml"), "formation", ROOT / "configs/scenarios"
        ),
        lambda p: load_scenario(str(p)),
    ),
    "fleet": (
        _absolute(_load(ROOT / "configs/fleets/exp1-square-line.yaml"), "formation", ROOT / "configs/fleets"),
        lambda p: load_fleet(str(p)),
    ),
    "inventory": (
        _absolute(_load(ROOT / "deploy/inventory.example.yaml"), "fleet", ROOT / "deploy"),
        load_inventory,
    ),
}


def check_file(load: Callable[[Path], object], doc: Any) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "file.yaml"
        path.write_text(yaml.safe_dump(doc, allow_unicode=True))
        start = time.monotonic()
        try:
            load(path)
        except TriformError as err:
            lines = str(err).splitlines()
            assert lines and all(line.startswith(str(path)) for line in lines), lines
        assert time.monotonic() - start < SECONDS_PER_FILE


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_the_unmutated_file_loads(kind: str) -> None:
    base, load = KINDS[kind]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "file.yaml"
        path.write_text(yaml.safe_dump(base))
        load(path)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_any_mutation_is_read_or_refused_in_one_line_per_problem(kind: str) -> None:
    base, load = KINDS[kind]

    @settings(
        max_examples=EXAMPLES_PER_KIND,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(mutated(base))
    def check(doc: Any) -> None:
        check_file(load, doc)

    check()
