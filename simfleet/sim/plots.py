"""Figures: paper-style trajectories, formation targets, error curves. Matplotlib with the Agg backend."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from agent.formation import Formation
from agent.metrics import shape_error, tolerance_of
from agent.types import FloatArray

_COLORS = plt.get_cmap("tab10")


def _color(i: int) -> tuple[float, float, float, float]:
    return tuple(_COLORS(i % 10))  # type: ignore[return-value]


def draw_edges(ax: Axes, p: FloatArray, formation: Formation, **kw: Any) -> None:
    for a, b in formation.edges.tolist():
        ax.plot([p[a, 0], p[b, 0]], [p[a, 1], p[b, 1]], **{"color": "0.3", "lw": 1.2, "zorder": 2, **kw})


def plot_formation(formation: Formation, out: Path) -> None:
    """The target shape: agents numbered, edges with desired distances, triplets shaded with Z*."""
    p = formation.targets
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    for t, z in zip(formation.triplets.tolist(), formation.tri_area, strict=True):
        poly = p[t]
        ax.fill(poly[:, 0], poly[:, 1], color="tab:blue" if z > 0 else "tab:red", alpha=0.12, zorder=1)
        c = poly.mean(axis=0)
        ax.text(c[0], c[1], f"{z:.3g}", ha="center", va="center", fontsize=7, color="tab:blue")
    draw_edges(ax, p, formation)
    if formation.n_agents <= 40:
        for (a, b), d in zip(formation.edges.tolist(), formation.edge_distance, strict=True):
            m = 0.5 * (p[a] + p[b])
            ax.text(m[0], m[1], f"{d:.3f}", fontsize=6, color="0.35", ha="center", va="bottom")
    ax.scatter(p[:, 0], p[:, 1], s=140 if formation.n_agents <= 40 else 20, c="white", edgecolors="k", zorder=3)
    if formation.n_agents <= 40:
        for i, (x, y) in enumerate(p):
            ax.text(x, y, str(i), ha="center", va="center", fontsize=8, zorder=4)
    ax.set_title(
        f"{formation.name}: {formation.n_agents} agents, {len(formation.edges)} edges, "
        f"{len(formation.triplets)} triplets\n(edge labels: distance m; shaded: triplets, Z* m²)",
        fontsize=9,
    )
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)


def plot_trajectory(
    t: FloatArray,
    points: FloatArray,
    formation: Formation,
    out: Path,
    title: str,
    tolerance: float | None = None,
) -> None:
    """Paper-style: each agent's path, start (o) and end (square), formation edges at the end; and the
    shape error over time with its tolerance."""
    tol = tolerance_of(formation.targets, tolerance)
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1.35, 1]})
    n = formation.n_agents
    many = n > 12
    for i in range(n if len(points) else 0):  # no samples yet: still a figure, with its axes and tolerance
        c = _color(i) if not many else (0.2, 0.4, 0.8, 0.5)
        ax.plot(points[:, i, 0], points[:, i, 1], color=c, lw=1.0 if not many else 0.5, zorder=1)
        ax.plot(*points[0, i], "o", color=c, ms=6 if not many else 3, mfc="white", zorder=3)
        ax.plot(*points[-1, i], "s", color=c, ms=7 if not many else 3, zorder=4)
        if not many:
            ax.annotate(str(i), points[-1, i], textcoords="offset points", xytext=(6, 6), fontsize=9, color=c)
    if len(points):
        draw_edges(ax, points[-1], formation, lw=1.0, color="k", alpha=0.7)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{title}\n(o start, ■ end, lines: formation edges at the end)", fontsize=9)
    err = shape_error(points, formation.targets)
    ax2.semilogy(t, np.maximum(err, 1e-6), color="k", lw=1.2, label="shape error (RMS, m)")
    ax2.axhline(tol, color="tab:red", ls="--", lw=1, label=f"tolerance {tol:.3g} m")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("m")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=8)
    ax2.set_title("shape error after best rotation + translation (no reflection)", fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
