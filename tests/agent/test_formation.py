"""Formation files: the contract's example, every validation error, Delaunay building, reconstruction."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.errors import FormationError
from agent.formation import build_formation, load_formation, load_formations
from agent.metrics import shape_error

ROOT = Path(__file__).resolve().parents[2]
CONTRACT = ROOT.parent / "shared" / "contracts" / "formation.example.yaml"


def triangle(**over: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "name": "tri",
        "agents": 3,
        "edges": [{"pair": [0, 1], "distance": 1.0}, {"pair": [1, 2], "distance": 1.0}, {"pair": [0, 2], "k": 0.852}],
        "triplets": [{"nodes": [0, 1, 2], "area": 0.433}],
    }
    base.update(over)
    return base


def problems(data: dict[str, Any]) -> list[str]:
    with pytest.raises(FormationError) as info:
        build_formation(data, "f.yaml")
    assert info.value.source == "f.yaml"
    assert all(line.startswith("f.yaml: ") for line in str(info.value).splitlines())
    return info.value.problems


@pytest.mark.skipif(not CONTRACT.is_file(), reason="shared contracts not beside the repository")
def test_the_contract_example_loads_both_kinds() -> None:
    hexagon, pentagon = load_formations(CONTRACT)
    assert hexagon.n_agents == 6 and len(hexagon.edges) == 9 and len(hexagon.triplets) == 4
    np.testing.assert_allclose(hexagon.edge_distance[-1], 0.8)
    np.testing.assert_allclose(hexagon.edge_k[-1], 0.4764, atol=1e-4)
    assert pentagon.n_agents == 5 and len(pentagon.triplets) == 3
    assert (pentagon.tri_area > 0).all()


def test_paper_hexagon_targets_match_the_notes_coordinates() -> None:
    f = load_formation(ROOT / "configs" / "formations" / "hexagon.yaml")
    notes = np.array([[0.4, 0.5], [0, 0.7], [-0.4, 0.5], [-0.4, 0], [0, -0.2], [0.4, 0]])
    assert float(shape_error(f.targets, notes)) < 1e-3
    assert f.reconstruction_residual < 1e-3


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (
            {"edges": [{"pair": [0, 1], "k": 0.8}, {"pair": [1, 7], "k": 0.8}]},
            "edges[1].pair: agent 7 is not one of 0..2",
        ),
        ({"edges": [{"pair": [0, 1], "k": 0.8}, {"pair": [1, 0], "k": 0.8}]}, "edges[1].pair: duplicate of edges[0]"),
        ({"edges": [{"pair": [0, 0], "k": 0.8}]}, "edges[0].pair: an edge joins two different agents"),
        ({"edges": [{"pair": [0, 1], "k": -1.0}]}, "edges[0].k: Input should be greater than or equal to 0.000001"),
        (
            {
                "edges": [
                    {"pair": [0, 1], "distance": 0.1},
                    {"pair": [1, 2], "distance": 1.0},
                    {"pair": [0, 2], "distance": 1.0},
                ]
            },
            "edges[0].distance: 0.1 m is not above delta",
        ),
        (
            {
                "edges": [
                    {"pair": [0, 1], "k": 0.852, "distance": 1.5},
                    {"pair": [1, 2], "distance": 1.0},
                    {"pair": [0, 2], "distance": 1.0},
                ]
            },
            "edges[0]: k = 0.852 encodes distance 1.0001 m, inconsistent",
        ),
        ({"triplets": [{"nodes": [0, 1, 2], "area": 0.0}]}, "triplets[0].area: a triplet needs a non-zero signed area"),
        ({"triplets": [{"nodes": [0, 1, 1], "area": 0.4}]}, "triplets[0].nodes: three different agents needed"),
        (
            {"edges": [{"pair": [0, 1], "k": 0.8}, {"pair": [1, 2], "k": 0.8}]},
            "triplets[0].nodes: side 2-0 is not an edge",
        ),
        ({"agents": 4}, "triplets: agent 3 is in no triplet"),
        ({"agents": 4}, "edges: the graph is not connected"),
        ({"colour": "red"}, "colour: Extra inputs are not permitted"),
        ({"edges": None}, "edges: required when no targets are given"),
        ({"targets": [[0, 0], [1, 0]], "edges": None, "triplets": None}, "targets: 2 points given for 3 agents"),
        ({"targets": [[0, 0], [1, 0], [2, 0]], "edges": None, "triplets": None}, "targets: cannot triangulate"),
        ({"targets": [[0, 0], [1, 0], [0.1, 0.1]], "edges": None, "triplets": None}, "targets: agents 0 and 2 are"),
        (
            {"triplets": [{"nodes": [0, 1, 2], "area": 0.4}, {"nodes": [2, 0, 1], "area": 0.4}]},
            "triplets[1].nodes: duplicate of triplets[0]",
        ),
    ],
)
def test_each_problem_is_named_with_its_field(change: dict[str, Any], expected: str) -> None:
    found = problems(triangle(**change))
    assert any(p.startswith(expected) for p in found), found


def test_all_problems_are_reported_at_once() -> None:
    found = problems(triangle(agents=5, triplets=[{"nodes": [0, 1, 2], "area": 0.0}]))
    assert len(found) >= 3


def test_targets_only_builds_a_delaunay_formation_with_solved_k() -> None:
    rng = np.random.default_rng(5)
    pts = rng.uniform(-2, 2, size=(30, 2))
    keep = [pts[0]]
    for q in pts[1:]:
        if min(np.hypot(*(q - o)) for o in keep) > 0.45:
            keep.append(q)
    targets = np.array(keep)
    f = build_formation({"agents": len(targets), "targets": targets.tolist()})
    assert (f.tri_area > 0).all()
    for (a, b), d in zip(f.edges.tolist(), f.edge_distance, strict=True):
        np.testing.assert_allclose(d, np.hypot(*(targets[a] - targets[b])), rtol=1e-12)
    np.testing.assert_allclose(f.targets, targets - targets.mean(axis=0))


def test_reconstructed_targets_meet_distances_and_areas() -> None:
    f = build_formation(triangle())
    d = np.hypot(*(f.targets[0] - f.targets[1]))
    np.testing.assert_allclose(d, 1.0, atol=1e-4)
    assert f.reconstruction_residual < 1e-3


def test_unreadable_and_invalid_yaml_files_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(FormationError, match="cannot read"):
        load_formation(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("agents: [1, 2\n")
    with pytest.raises(FormationError, match="not valid YAML") as info:
        load_formation(bad)
    assert str(bad) in str(info.value)


@pytest.mark.parametrize("name", ["hexagon", "rectangle", "square", "two-triangles"])
def test_reconstructed_targets_are_scipy_s_least_squares_to_the_last_rounding_unit(name: str) -> None:
    """The Gauss-Newton polish lands where ``scipy.optimize.least_squares`` does (to 1e-12..5e-12 m before the
    0.1 nm rounding, so at most one rounding unit after it) and leaves no larger residual."""
    from scipy.optimize import least_squares

    import agent.formation as formation

    seen: list[tuple[np.ndarray, np.ndarray, float, float]] = []
    polish = formation._least_squares_polish

    def both(p, edges, dist, triplets, area, residuals):  # type: ignore[no-untyped-def]
        mine = polish(p, edges, dist, triplets, area, residuals)
        ref = least_squares(residuals, p.ravel(), xtol=1e-15, ftol=1e-15, gtol=1e-15).x.reshape(-1, 2)
        i, j = int(triplets[0][0]), int(triplets[0][1])
        turned = []
        for q in (mine, ref):
            q = q - q.mean(axis=0)
            c, s = (q[j] - q[i]) / float(np.hypot(*(q[j] - q[i])))
            turned.append(q @ np.array([[c, -s], [s, c]]))
        cost = [float(np.sum(residuals(q.ravel()) ** 2)) for q in (mine, ref)]
        seen.append((turned[0], turned[1], cost[0], cost[1]))
        return mine

    monkey = pytest.MonkeyPatch()
    monkey.setattr(formation, "_least_squares_polish", both)
    try:
        load_formation(Path(f"configs/formations/{name}.yaml"))
    finally:
        monkey.undo()
    assert seen, "the formation file gives no targets, so they are reconstructed"
    for mine, ref, cost_mine, cost_ref in seen:
        np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-11)
        assert cost_mine <= cost_ref * (1 + 1e-9)
