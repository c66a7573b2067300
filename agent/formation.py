"""Formation files: the pydantic model, loading, validation, Delaunay building, and target coordinates.

A formation is given either by edges (each with ``k`` or a desired ``distance``) and triplets (each
with a signed ``area``), or by ``targets`` alone, from which edges and triplets come from a Delaunay
triangulation, ``k`` from each distance and ``Z*`` from the signed areas. Either way the resolved
:class:`Formation` has target coordinates, so shapes can be compared.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from agent.defaults import MAX_AGENTS, Coord
from agent.errors import FormationError
from agent.files import pydantic_problems, read_yaml_documents
from agent.law import LawGraph, distance_from_k, k_from_distance, signed_area
from agent.types import FloatArray, IntArray

K_DISTANCE_TOL_M = 1e-3
MAX_EDGE_M = 100.0
"""Longest desired distance (m) of an edge: a formation larger than this is no lab's (and k grows as d^2)."""
MIN_K_M = 1e-6
"""Smallest ``k`` (m) accepted: it already puts the desired distance within 10 um of ``delta``."""
MAX_K_M = 1e6
"""Largest ``k`` (m) accepted; it encodes a desired distance of about 100 m."""
MAX_GAIN = 1e4
"""Largest ``alpha`` or area gain accepted: beyond it the law is too stiff for any step."""
MIN_AREA_M2 = 1e-9


class EdgeSpec(BaseModel):
    """One edge: ``k`` (m), or the desired ``distance`` (m) from which ``k`` is solved, or both if they agree."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    pair: tuple[int, int]
    k: float | None = Field(default=None, ge=MIN_K_M, le=MAX_K_M)
    distance: float | None = None
    alpha: float | None = Field(default=None, gt=0.0, le=MAX_GAIN)


class TripletSpec(BaseModel):
    """One triplet (i, j, k) with its desired signed area Z* (m^2), positive when anticlockwise."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    nodes: tuple[int, int, int]
    area: float | None = None
    gain: float | None = Field(default=None, gt=0.0, le=MAX_GAIN)


class FormationSpec(BaseModel):
    """The formation file as written (see ``shared/contracts/formation.example.yaml``)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str = "formation"
    agents: int = Field(ge=3, le=MAX_AGENTS)
    delta: float = Field(default=0.2, gt=0.0, le=100.0)
    alpha: float = Field(default=0.7, gt=0.0, le=MAX_GAIN)
    area_gain: float = Field(default=10.0, gt=0.0, le=MAX_GAIN)
    edges: list[EdgeSpec] | None = Field(default=None, max_length=4 * MAX_AGENTS)
    triplets: list[TripletSpec] | None = Field(default=None, max_length=4 * MAX_AGENTS)
    targets: list[tuple[Coord, Coord]] | None = Field(default=None, max_length=MAX_AGENTS)


@dataclass(frozen=True)
class Formation:
    """A validated formation with every value resolved; arrays are read-only by convention."""

    name: str
    n_agents: int
    delta: float
    edges: IntArray
    edge_k: FloatArray
    edge_distance: FloatArray
    edge_alpha: FloatArray
    triplets: IntArray
    tri_area: FloatArray
    tri_gain: FloatArray
    targets: FloatArray
    reconstruction_residual: float
    source: str = "<formation>"

    def law_graph(self) -> LawGraph:
        return LawGraph(
            n_agents=self.n_agents,
            delta=self.delta,
            edges=self.edges,
            edge_k=self.edge_k,
            edge_alpha=self.edge_alpha,
            triplets=self.triplets,
            tri_gain=self.tri_gain,
            tri_area=self.tri_area,
        )

    def neighbours(self, i: int) -> list[int]:
        """Agents connected to ``i``, in edge order."""
        out: list[int] = []
        for a, b in self.edges.tolist():
            if a == i:
                out.append(b)
            elif b == i:
                out.append(a)
        return out

    def to_spec(self) -> dict[str, Any]:
        """A plain mapping in the file format, with both ``k`` and ``distance`` for every edge."""
        return {
            "name": self.name,
            "agents": self.n_agents,
            "delta": self.delta,
            "edges": [
                {"pair": [int(a), int(b)], "k": float(k), "distance": float(d), "alpha": float(al)}
                for (a, b), k, d, al in zip(
                    self.edges.tolist(), self.edge_k, self.edge_distance, self.edge_alpha, strict=True
                )
            ],
            "triplets": [
                {"nodes": [int(x) for x in t], "area": float(z), "gain": float(g)}
                for t, z, g in zip(self.triplets.tolist(), self.tri_area, self.tri_gain, strict=True)
            ],
            "targets": [[float(x), float(y)] for x, y in self.targets],
        }


def _connected(n: int, edges: list[tuple[int, int]]) -> bool:
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in edges:
        parent[find(a)] = find(b)
    return len({find(i) for i in range(n)}) == 1


def delaunay_triplets(targets: FloatArray) -> list[tuple[int, int, int]]:
    """Anticlockwise triangles of a Delaunay triangulation of ``targets``, slivers dropped."""
    from scipy.spatial import Delaunay, QhullError

    try:
        tri = Delaunay(targets)
    except QhullError as exc:
        raise ValueError(f"cannot triangulate the targets ({str(exc).splitlines()[0]})") from exc
    scale = float(np.ptp(targets, axis=0).max()) ** 2
    out = []
    for a, b, c in tri.simplices.tolist():
        z = float(signed_area(targets[a] - targets[b], targets[a] - targets[c]))
        if abs(z) <= 1e-9 * scale:
            continue
        out.append((a, b, c) if z > 0 else (a, c, b))
    return out


def _circle_point(pa: FloatArray, pb: FloatArray, ra: float, rb: float, sign: float) -> FloatArray:
    """Point at ``ra`` from ``pa`` and ``rb`` from ``pb``, on the side where area(a, b, point) has ``sign``."""
    d = float(np.hypot(*(pb - pa)))
    if d < 1e-12:
        return np.asarray(pa + np.array([ra, 0.0]), dtype=np.float64)
    a = (ra * ra - rb * rb + d * d) / (2.0 * d)
    h = float(np.sqrt(max(ra * ra - a * a, 0.0)))
    ex = (pb - pa) / d
    ey = np.array([-ex[1], ex[0]])
    out: FloatArray = pa + a * ex + np.copysign(h, sign) * ey
    return out


GAUSS_NEWTON_ITERATIONS = 200
"""Most Gauss-Newton steps :func:`reconstruct_targets` takes (a consistent triangulation needs two or three)."""


def _least_squares_polish(
    p: FloatArray,
    edges: IntArray,
    dist: FloatArray,
    triplets: IntArray,
    area: FloatArray,
    residuals: Callable[[FloatArray], FloatArray],
) -> FloatArray:
    """Coordinates (n, 2) near ``p`` minimising the squared distance and area residuals: damped Gauss-Newton.

    Each step solves the linearised problem in the least-squares sense (``numpy.linalg.lstsq``: the minimum-norm
    step, so the residuals' blindness to translation and rotation moves nothing) and halves it until the squared
    residual does not grow; it stops when a step no longer lowers it.
    """
    n = len(p)
    x = p.ravel().copy()
    m_e, m_t = len(edges), len(triplets)
    rows_e, rows_t = np.arange(m_e), m_e + np.arange(m_t)
    res = residuals(x)
    cost = float(np.sum(res**2))
    for _ in range(GAUSS_NEWTON_ITERATIONS):
        q = x.reshape(n, 2)
        jac = np.zeros((m_e + m_t, 2 * n))
        rel = q[edges[:, 0]] - q[edges[:, 1]]
        unit = rel / np.maximum(np.hypot(rel[:, 0], rel[:, 1]), 1e-300)[:, None]
        for c in range(2):
            jac[rows_e, 2 * edges[:, 0] + c] += unit[:, c]
            jac[rows_e, 2 * edges[:, 1] + c] -= unit[:, c]
        u = q[triplets[:, 0]] - q[triplets[:, 1]]
        v = q[triplets[:, 0]] - q[triplets[:, 2]]
        # Z = (u_x v_y - u_y v_x) / 2 with u = q_i - q_j, v = q_i - q_k
        d_u = 0.5 * np.column_stack((v[:, 1], -v[:, 0]))
        d_v = 0.5 * np.column_stack((-u[:, 1], u[:, 0]))
        for c in range(2):
            jac[rows_t, 2 * triplets[:, 0] + c] += d_u[:, c] + d_v[:, c]
            jac[rows_t, 2 * triplets[:, 1] + c] -= d_u[:, c]
            jac[rows_t, 2 * triplets[:, 2] + c] -= d_v[:, c]
        step = np.linalg.lstsq(jac, -res, rcond=None)[0]
        for _halving in range(40):
            trial = x + step
            trial_res = residuals(trial)
            trial_cost = float(np.sum(trial_res**2))
            if trial_cost <= cost:
                break
            step = 0.5 * step
        else:
            break  # every step raises the residual: at its minimum to rounding
        improved = trial_cost < cost
        x, res, cost = trial, trial_res, trial_cost
        if not improved:
            break
    out: FloatArray = x.reshape(n, 2)
    return out


def reconstruct_targets(
    n: int, edges: IntArray, dist: FloatArray, triplets: IntArray, area: FloatArray, seed: int = 0
) -> tuple[FloatArray, float]:
    """Coordinates meeting the distances and signed areas: placement triangle by triangle, then least squares.

    Returns the centred coordinates and the largest residual (m or m^2) left.
    """
    dmap = {}
    for (a, b), d in zip(edges.tolist(), dist.tolist(), strict=True):
        dmap[(a, b)] = dmap[(b, a)] = d
    p = np.full((n, 2), np.nan)
    i, j, k = triplets[0].tolist()
    p[i] = (0.0, 0.0)
    p[j] = (dmap[(i, j)], 0.0)
    p[k] = _circle_point(p[i], p[j], dmap[(i, k)], dmap[(j, k)], float(area[0]))
    changed = True
    while changed:
        changed = False
        for t, z in zip(triplets.tolist(), area.tolist(), strict=True):
            for r in range(3):
                a, b, c = t[r], t[(r + 1) % 3], t[(r + 2) % 3]
                if np.isnan(p[c, 0]) and not np.isnan(p[a, 0]) and not np.isnan(p[b, 0]):
                    p[c] = _circle_point(p[a], p[b], dmap[(a, c)], dmap[(b, c)], z)
                    changed = True
    rng = np.random.default_rng(seed)
    missing = np.isnan(p[:, 0])
    p[missing] = rng.uniform(-1.0, 1.0, size=(int(missing.sum()), 2)) * float(dist.max())

    def residuals(x: FloatArray) -> FloatArray:
        q = x.reshape(n, 2)
        rel = q[edges[:, 0]] - q[edges[:, 1]]
        z = signed_area(q[triplets[:, 0]] - q[triplets[:, 1]], q[triplets[:, 0]] - q[triplets[:, 2]])
        return np.concatenate((np.hypot(rel[:, 0], rel[:, 1]) - dist, z - area))

    q = _least_squares_polish(p, edges, dist, triplets, area, residuals)
    q = q - q.mean(axis=0)
    # The residuals do not see a rotation, so the solver's path leaves the shape turned by whatever its last bits
    # decide (milliradians, and not the same on two CPUs); turn it back so that the first edge points along +x,
    # as the placement started it.
    e = q[j] - q[i]
    c, s = e / float(np.hypot(e[0], e[1]))
    q = q @ np.array([[c, -s], [s, c]])
    # Rounded to 0.1 nm: the solver's last bits, which two machines' linear algebra need not share, go no further.
    q = np.round(q, 10) + 0.0
    return q, float(np.abs(residuals(q.ravel())).max())


def build_formation(data: Mapping[str, Any], source: str = "<formation>") -> Formation:
    """Validate a formation mapping and resolve every value; raises :class:`FormationError`."""
    try:
        spec = FormationSpec.model_validate(data)
    except ValidationError as err:
        raise FormationError(source, pydantic_problems(err)) from None
    problems: list[str] = []
    n = spec.agents
    targets = None
    if spec.targets is not None:
        targets = np.asarray(spec.targets, dtype=float)
        if targets.shape != (n, 2):
            problems.append(f"targets: {len(spec.targets)} points given for {n} agents")
            targets = None
        elif not np.isfinite(targets).all():
            problems.append("targets: every coordinate must be finite")
            targets = None
    if spec.edges is None and targets is None:
        problems.append("edges: required when no targets are given")
    if spec.triplets is None and spec.edges is not None and targets is None:
        problems.append("triplets: required when no targets are given")
    if problems:
        raise FormationError(source, problems)

    if spec.edges is None:
        assert targets is not None
        try:
            tri_nodes = [t.nodes for t in spec.triplets] if spec.triplets is not None else delaunay_triplets(targets)
        except ValueError as exc:
            raise FormationError(source, [f"targets: {exc}"]) from None
        pairs = sorted({tuple(sorted((t[a], t[(a + 1) % 3]))) for t in tri_nodes for a in range(3)})
        edge_specs = [EdgeSpec(pair=(a, b)) for a, b in pairs]
        tri_specs = spec.triplets if spec.triplets is not None else [TripletSpec(nodes=t) for t in tri_nodes]
    else:
        edge_specs = spec.edges
        tri_specs = spec.triplets or []

    seen: dict[tuple[int, int], int] = {}
    for e_idx, e in enumerate(edge_specs):
        where = f"edges[{e_idx}]"
        a, b = e.pair
        for x in (a, b):
            if not 0 <= x < n:
                problems.append(f"{where}.pair: agent {x} is not one of 0..{n - 1}")
        if a == b:
            problems.append(f"{where}.pair: an edge joins two different agents, got [{a}, {b}]")
        key = (min(a, b), max(a, b))
        if key in seen:
            problems.append(f"{where}.pair: duplicate of edges[{seen[key]}] ({key[0]}-{key[1]})")
        seen.setdefault(key, e_idx)
    if problems:
        raise FormationError(source, problems)

    dist = np.empty(len(edge_specs))
    kval = np.empty(len(edge_specs))
    for e_idx, e in enumerate(edge_specs):
        where = f"edges[{e_idx}]"
        a, b = e.pair
        d_given = e.distance
        if d_given is None and e.k is None and targets is not None:
            d_given = float(np.hypot(*(targets[a] - targets[b])))
        if d_given is not None and not d_given > spec.delta:
            problems.append(f"{where}.distance: {d_given:g} m is not above delta = {spec.delta:g} m")
            continue
        if d_given is not None and d_given > MAX_EDGE_M:
            problems.append(f"{where}.distance: {d_given:g} m is longer than {MAX_EDGE_M:g} m")
            continue
        if e.k is not None:
            try:
                d_k = distance_from_k(e.k, spec.delta)
            except (ValueError, RuntimeError):
                problems.append(f"{where}.k: {e.k:g} encodes no desired distance with delta = {spec.delta:g} m")
                continue
            if d_given is not None and abs(d_k - d_given) > K_DISTANCE_TOL_M:
                problems.append(
                    f"{where}: k = {e.k:g} encodes distance {d_k:.4f} m, inconsistent with distance = {d_given:g} m"
                )
                continue
            kval[e_idx], dist[e_idx] = e.k, d_k
        elif d_given is not None:
            try:
                kval[e_idx], dist[e_idx] = k_from_distance(d_given, spec.delta), d_given
            except (ValueError, RuntimeError):
                problems.append(f"{where}.distance: no k holds {d_given:g} m with delta = {spec.delta:g} m")
        else:
            problems.append(f"{where}: give k or distance")

    tri_seen: dict[frozenset[int], int] = {}
    areas = np.empty(len(tri_specs))
    in_triplet = np.zeros(n, dtype=bool)
    for t_idx, t in enumerate(tri_specs):
        where = f"triplets[{t_idx}]"
        bad = [x for x in t.nodes if not 0 <= x < n]
        if bad:
            problems.append(f"{where}.nodes: agent {bad[0]} is not one of 0..{n - 1}")
            continue
        if len(set(t.nodes)) != 3:
            problems.append(f"{where}.nodes: three different agents needed, got {list(t.nodes)}")
            continue
        tkey = frozenset(t.nodes)
        if tkey in tri_seen:
            problems.append(f"{where}.nodes: duplicate of triplets[{tri_seen[tkey]}]")
        tri_seen.setdefault(tkey, t_idx)
        i, j, k = t.nodes
        for a, b in ((i, j), (j, k), (k, i)):
            if (min(a, b), max(a, b)) not in seen:
                problems.append(f"{where}.nodes: side {a}-{b} is not an edge")
        in_triplet[list(t.nodes)] = True
        z = t.area
        if z is None and targets is not None:
            z = float(signed_area(targets[i] - targets[j], targets[i] - targets[k]))
        if z is None:
            problems.append(f"{where}.area: required when no targets are given")
            continue
        if abs(z) < MIN_AREA_M2:
            problems.append(f"{where}.area: a triplet needs a non-zero signed area, got {z:g}")
        areas[t_idx] = z
    if not tri_specs:
        problems.append("triplets: at least one triplet is needed")
    for x in np.flatnonzero(~in_triplet).tolist():
        problems.append(f"triplets: agent {x} is in no triplet")
    if not _connected(n, list(seen)):
        problems.append("edges: the graph is not connected")
    if targets is not None:
        diff = targets[:, None, :] - targets[None, :, :]
        d_all = np.hypot(diff[..., 0], diff[..., 1]) + np.eye(n) * 1e9
        ia, ib = (int(x) for x in np.unravel_index(int(np.argmin(d_all)), d_all.shape))
        if d_all[ia, ib] <= spec.delta:
            problems.append(
                f"targets: agents {ia} and {ib} are {d_all[ia, ib]:.4g} m apart, not above delta = {spec.delta:g} m"
            )
    if problems:
        raise FormationError(source, problems)

    edges = np.array([e.pair for e in edge_specs], dtype=np.int64)
    triplets = np.array([t.nodes for t in tri_specs], dtype=np.int64)
    if targets is None:
        targets, residual = reconstruct_targets(n, edges, dist, triplets, areas)
    else:
        targets = targets - targets.mean(axis=0)
        residual = 0.0
    return Formation(
        name=spec.name,
        n_agents=n,
        delta=spec.delta,
        edges=edges,
        edge_k=kval,
        edge_distance=dist,
        edge_alpha=np.array([e.alpha if e.alpha is not None else spec.alpha for e in edge_specs]),
        triplets=triplets,
        tri_area=areas,
        tri_gain=np.array([t.gain if t.gain is not None else spec.area_gain for t in tri_specs]),
        targets=targets,
        reconstruction_residual=residual,
        source=source,
    )


def load_formations(path: Path) -> list[Formation]:
    """All formations of a file (one per YAML document)."""
    docs = read_yaml_documents(path, FormationError)
    if not docs:
        raise FormationError(str(path), ["the file holds no formation"])
    out = []
    problems: list[str] = []
    for n_doc, doc in enumerate(docs):
        src = str(path) if len(docs) == 1 else f"{path} (document {n_doc + 1})"
        if not isinstance(doc, Mapping):
            problems.append(f"document {n_doc + 1}: a formation is a mapping")
            continue
        try:
            out.append(build_formation(doc, src))
        except FormationError as err:
            problems.extend(f"{err.source}: {p}" if err.source != str(path) else p for p in err.problems)
    if problems:
        raise FormationError(str(path), problems)
    return out


def load_formation(path: Path) -> Formation:
    """The one formation in ``path``."""
    forms = load_formations(path)
    if len(forms) != 1:
        raise FormationError(str(path), [f"holds {len(forms)} formations; give a file with one"])
    return forms[0]
