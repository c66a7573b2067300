"""Figures of experiment folders: outcome bars and convergence-time curves (Monte-Carlo), loss x latency
heatmaps (sweeps), growth with the number of agents (large formations). Matplotlib figures without pyplot (each
saved by its own canvas: no backend or figure manager to import)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, NullLocator

from simfleet.experiments.groups import TrialRecord

OUTCOME_COLORS = {
    "formed": "tab:green",
    "out_of_order": "tab:orange",
    "reflected": "tab:purple",
    "folded": "tab:brown",
    "not_formed": "tab:gray",
    "left_domain": "tab:red",
}


def _subplots(*grid: int, figsize: tuple[float, float], **kw: Any) -> tuple[Figure, Any]:
    """A figure and its axes, as ``pyplot.subplots`` gives them."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*grid, **kw)


def _save(fig: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def plot_outcomes(groups: dict[str, dict[str, Any]], title: str, path: Path) -> Path:
    """Stacked outcome fractions per group, with the success rate's 95% interval."""
    names = list(groups)
    fig, ax = _subplots(figsize=(max(4.5, 1.3 * len(names) + 2.5), 4.2))
    x = np.arange(len(names))
    bottom = np.zeros(len(names))
    for outcome, color in OUTCOME_COLORS.items():
        vals = np.array([groups[g]["outcomes"].get(outcome, {"rate": 0.0})["rate"] for g in names])
        if vals.any():
            ax.bar(x, vals, 0.6, bottom=bottom, color=color, label=outcome.replace("_", " "))
            bottom += vals
    succ = [groups[g]["success"] for g in names]
    ax.errorbar(
        x,
        [s["rate"] for s in succ],
        yerr=[[s["rate"] - s["lo"] for s in succ], [s["hi"] - s["rate"] for s in succ]],
        fmt="none",
        ecolor="k",
        capsize=4,
    )
    for xi, s in zip(x, succ, strict=True):
        ax.text(float(xi), 1.02, f"{100 * s['rate']:.1f}%", ha="center", fontsize=8)
    ax.set_xticks(x, [g.replace("/", "\n") for g in names], fontsize=8)
    ax.set_ylim(0, 1.1)
    ax.set_ylabel("fraction of trials")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    return _save(fig, path)


def plot_convergence(records: dict[str, list[TrialRecord]], duration: float, title: str, path: Path) -> Path:
    """Fraction of trials formed (and staying formed) by time t, per group; and the histogram of those times."""
    fig, (ax, ax2) = _subplots(1, 2, figsize=(10, 4))
    every = [r.convergence_time_s for rs in records.values() for r in rs if r.success and r.convergence_time_s]
    top = min(duration, 1.05 * max(every)) if every else duration
    bins = np.linspace(0.0, top, 41)
    for name, recs in records.items():
        times = np.sort([r.convergence_time_s for r in recs if r.success and r.convergence_time_s is not None])
        n = max(1, len(recs))
        ax.step(np.concatenate(([0.0], times, [duration])), np.arange(len(times) + 2).clip(max=len(times)) / n,
                where="post", label=f"{name} ({len(times)}/{len(recs)})")  # fmt: skip
        if len(times):
            ax2.hist(times, bins=bins, histtype="step", lw=1.5, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("fraction of trials formed")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax2.set_xlabel("convergence time (s)")
    ax2.set_ylabel("trials (log scale)")
    ax2.set_yscale("log")
    ax2.yaxis.set_minor_locator(NullLocator())  # decades only: the minor ticks' layout was half the figure's time
    ax2.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))  # 1, 10, 100: plain text, not mathtext
    ax2.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def plot_sweep(cells: list[dict[str, Any]], key: str, label: str, title: str, path: Path) -> Path:
    """Heatmaps of ``key`` (from each cell's summary) over loss (x) x latency (y), one panel per method."""
    methods = sorted({c["method"] for c in cells})
    losses = sorted({c["loss"] for c in cells})
    lats = sorted({c["latency_s"] for c in cells})
    fig, axes = _subplots(1, len(methods), figsize=(4.6 * len(methods) + 0.8, 4.0), squeeze=False)
    is_rate = key == "success"
    for ax, m in zip(axes[0], methods, strict=True):
        grid = np.full((len(lats), len(losses)), np.nan)
        for c in cells:
            if c["method"] != m:
                continue
            v = c["summary"][key]
            val = v["rate"] if is_rate else (v["p50"] if v else np.nan)
            grid[lats.index(c["latency_s"]), losses.index(c["loss"])] = val
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis" if is_rate else "magma_r",
                       vmin=0.0 if is_rate else None, vmax=1.0 if is_rate else None)  # fmt: skip
        for (yi, xi), v in np.ndenumerate(grid):
            txt = "-" if np.isnan(v) else (f"{100 * v:.0f}%" if is_rate else f"{v:.1f}")
            ax.text(xi, yi, txt, ha="center", va="center", fontsize=8, color="w" if is_rate and v < 0.6 else "k")
        ax.set_xticks(range(len(losses)), [f"{x:g}" for x in losses])
        ax.set_yticks(range(len(lats)), [f"{1000 * y:g}" for y in lats])
        ax.set_xlabel("packet loss (probability per message)")
        ax.set_ylabel("latency (ms)")
        ax.set_title(m, fontsize=9)
        fig.colorbar(im, ax=ax, label=label, shrink=0.85)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def plot_large(cells: list[dict[str, Any]], title: str, path: Path) -> Path:
    """Convergence time, success and cost per agent-step against the number of agents, per shape."""
    fig, axes = _subplots(1, 3, figsize=(14, 4))
    for shape in sorted({c["shape"] for c in cells}):
        cs = sorted((c for c in cells if c["shape"] == shape), key=lambda c: c["agents"])
        n = [c["agents"] for c in cs]
        med = [c["summary"]["convergence_time_s"]["p50"] if c["summary"]["convergence_time_s"] else np.nan for c in cs]
        p90 = [c["summary"]["convergence_time_s"]["p90"] if c["summary"]["convergence_time_s"] else np.nan for c in cs]
        line = axes[0].plot(n, med, "o-", label=f"{shape} (median)")[0]
        axes[0].plot(n, p90, "x--", color=line.get_color(), label=f"{shape} (p90)")
        axes[1].errorbar(
            n,
            [c["summary"]["success"]["rate"] for c in cs],
            yerr=[
                [c["summary"]["success"]["rate"] - c["summary"]["success"]["lo"] for c in cs],
                [c["summary"]["success"]["hi"] - c["summary"]["success"]["rate"] for c in cs],
            ],
            fmt="o-",
            capsize=3,
            label=shape,
        )
        axes[2].plot(n, [c["summary"]["cpu_ns_per_agent_step"] for c in cs], "o-", label=shape)
    axes[0].set_ylabel("convergence time (s)")
    axes[1].set_ylabel("success rate")
    axes[1].set_ylim(0, 1.05)
    axes[2].set_ylabel("CPU ns per agent-step")
    for ax in axes:
        ax.set_xlabel("agents")
        ax.set_xscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)
