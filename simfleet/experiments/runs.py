"""The experiments behind ``triform experiment``: Monte-Carlo, loss x latency sweeps, large formations.

Each writes, in its folder: ``experiment.json``, ``trials.jsonl`` (appended as chunks finish; a rerun with the
same settings resumes), ``trials.csv``, ``results.json`` and figures; Monte-Carlo runs also save failed trials
as scenario files under ``failed/``.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from agent.files import write_json
from agent.formation import Formation, build_formation, load_formation
from agent.safetyspec import SafetySpec
from simfleet.batch.cluster import open_cluster
from simfleet.batch.spec import PREDICT_CAP_S, BatchSpec, NetworkSpec, Prediction
from simfleet.experiments.groups import (
    CsvStream,
    Group,
    TrialRecord,
    check_experiment,
    run_groups,
    save_failures,
    summarize_group,
)
from simfleet.world.scenario import Method, RobotSpec, resolve_config
from simfleet.world.starts import ShapeKind, StartKind, shape_targets

METHODS: tuple[Method, ...] = ("proposed", "conventional")


class Bar(Protocol):
    """What the runs report progress to (the CLI passes a rich progress bar)."""

    def total(self, n: int) -> None: ...
    def advance(self, k: int) -> None: ...


@dataclass(frozen=True)
class Common:
    """Settings shared by every kind of experiment."""

    trials: int
    seed: int = 0
    duration: float = 30.0
    dt: float = 0.01
    order: int = 1
    robot: RobotSpec = field(default_factory=RobotSpec)
    workers: int | None = None
    fresh: bool = False
    command: str = ""
    """The command line that asked for the run (recorded, not compared on resume)."""
    safety: bool = True
    """Whether the safety filter runs (``agent.safety``, default settings)."""
    cluster: str | None = None
    """A Dask scheduler's address, or ``local`` (:mod:`simfleet.batch.cluster`); not recorded: it changes no result."""

    def meta(self) -> dict[str, Any]:
        return {
            "command": self.command,
            "trials": self.trials,
            "seed": self.seed,
            "duration_s": self.duration,
            "dt_s": self.dt,
            "order": self.order,
            "robot": self.robot.model_dump(),
            "safety": self.safety_spec().model_dump(),
        }

    def safety_spec(self) -> SafetySpec:
        return SafetySpec(enabled=self.safety)


def load_named_formation(name_or_path: str) -> Formation:
    """A formation file, or the name of one in ``configs/formations``."""
    return load_formation(resolve_config(name_or_path, "formations"))


def _spec(f: Formation, method: Method, c: Common, network: NetworkSpec | None = None) -> BatchSpec:
    return BatchSpec(
        formation=f,
        method=method,
        robot=c.robot,
        dt=c.dt,
        duration=c.duration,
        network=network or NetworkSpec(),
        order=c.order,
        safety=c.safety_spec(),
    )


def _filter(c: Common) -> str:
    return "safety filter on" if c.safety else "law alone"


def _run(
    out: Path,
    kind: str,
    meta: dict[str, Any],
    groups: list[Group],
    c: Common,
    bar: Bar | None,
    on_chunk: Callable[[Group, list[TrialRecord], np.ndarray], None] | None = None,
) -> dict[str, list[TrialRecord]]:
    with open_cluster(c.cluster) as cluster:  # refused before anything is written
        check_experiment(out, {"kind": kind, **meta, **c.meta()}, c.fresh)
        if bar is not None:
            bar.total(sum(c.trials * g.spec.n_steps for g in groups))
        csv = CsvStream(out / "trials.csv")

        def chunk_done(g: Group, chunk: list[TrialRecord], poses: np.ndarray) -> None:
            csv.add(chunk)
            if on_chunk is not None:
                on_chunk(g, chunk, poses)

        recs: list[TrialRecord] | None = None
        try:
            # the figures' matplotlib (about a second of imports) loads while the first chunk runs
            recs = run_groups(
                out, groups, c.trials, c.seed, progress=bar.advance if bar else None, on_chunk=chunk_done,
                workers=c.workers, cluster=cluster, meanwhile=_import_plots,
            )  # fmt: skip
        finally:
            csv.close(recs)
    by_group: dict[str, list[TrialRecord]] = {g.name: [] for g in groups}
    for r in recs:
        by_group[r.group].append(r)
    return by_group


def _import_plots() -> None:
    from simfleet.experiments import plots  # noqa: F401


def _write_results(out: Path, kind: str, cells: list[dict[str, Any]], figures: list[Path]) -> dict[str, Any]:
    res = {
        "kind": kind,
        "experiment": json.loads((out / "experiment.json").read_text()),
        "groups": cells,
        "figures": [str(p.relative_to(out)) for p in figures],
    }
    write_json(out / "results.json", res)
    return res


def network_meta(net: NetworkSpec) -> dict[str, Any]:
    """An experiment's network settings as its ``experiment.json`` keeps them (without prediction, as before it
    existed, so that earlier folders still resume)."""
    out = asdict(net)
    if net.predict == "none":
        del out["predict"], out["predict_cap_s"]
    return out


def montecarlo(
    formation: str,
    out: Path,
    c: Common,
    methods: Sequence[Method] = METHODS,
    starts: Sequence[StartKind] = ("random",),
    network: NetworkSpec | None = None,
    max_failures: int = 50,
    bar: Bar | None = None,
) -> dict[str, Any]:
    """Success, outcomes, convergence times, reflections, collisions and stuck runs of many random trials."""
    f = load_named_formation(formation)
    net = network or NetworkSpec()
    groups = [Group(f"{m}/{s}", _spec(f, m, c, net), s) for s in starts for m in methods]
    failed = out / "failed"

    def keep_failures(g: Group, recs: list[TrialRecord], poses: np.ndarray) -> None:
        if not net.active:
            save_failures(failed, g, recs, poses, max_failures)

    meta = {
        "formation": f.name,
        "formation_spec": f.to_spec(),
        "methods": list(methods),
        "starts": list(starts),
        "network": network_meta(net),
    }
    by_group = _run(out, "montecarlo", meta, groups, c, bar, keep_failures)
    cells: list[dict[str, Any]] = [
        {
            "name": g.name,
            "method": g.spec.method,
            "start": g.start,
            "summary": summarize_group(by_group[g.name], g.spec),
        }
        for g in groups
    ]
    from simfleet.experiments import plots as exp_plots

    title = f"{f.name}, {c.robot.model}, {c.trials} trials per group, {c.duration:g} s, {_filter(c)}"
    figs = [
        exp_plots.plot_outcomes({x["name"]: x["summary"] for x in cells}, f"outcomes: {title}", out / "outcomes.png"),
        exp_plots.plot_convergence(by_group, c.duration, f"convergence: {title}", out / "convergence.png"),
    ]
    return _write_results(out, "montecarlo", cells, figs)


def sweep(
    formation: str,
    out: Path,
    c: Common,
    losses: Sequence[float],
    latencies: Sequence[float],
    methods: Sequence[Method] = METHODS,
    start: StartKind = "random",
    noise_m: float = 0.0,
    bar: Bar | None = None,
    predict: Prediction = "none",
    predict_cap_s: float = PREDICT_CAP_S,
) -> dict[str, Any]:
    """The loss x latency grid for each method, every point under the measured-network model, same starts;
    ``predict`` the receivers' latency compensation (:class:`simfleet.batch.engine.NetworkSpec`)."""
    f = load_named_formation(formation)
    groups = []
    tag = (
        ""
        if predict == "none"
        else f"/predict={predict}" + ("" if predict_cap_s == PREDICT_CAP_S else f"<={predict_cap_s:g}")
    )
    for m in methods:
        for lat in latencies:
            for loss in losses:
                net = NetworkSpec(
                    latency_s=lat,
                    loss=loss,
                    noise_m=noise_m,
                    measured=True,
                    predict=predict,
                    predict_cap_s=predict_cap_s,
                )
                groups.append(Group(f"{m}/loss={loss:g}/latency={lat:g}{tag}", _spec(f, m, c, net), start))
    meta: dict[str, Any] = {
        "formation": f.name,
        "formation_spec": f.to_spec(),
        "methods": list(methods),
        "start": start,
        "losses": list(losses),
        "latencies_s": list(latencies),
        "noise_m": noise_m,
    }
    if predict != "none":
        meta["predict"], meta["predict_cap_s"] = predict, predict_cap_s
    by_group = _run(out, "sweep", meta, groups, c, bar)
    cells = [
        {
            "name": g.name,
            "method": g.spec.method,
            "loss": g.spec.network.loss,
            "latency_s": g.spec.network.latency_s,
            "latency_steps": g.spec.delay_steps,
            "summary": summarize_group(by_group[g.name], g.spec),
        }
        for g in groups
    ]
    from simfleet.experiments import plots as exp_plots

    title = f"{f.name}, {c.robot.model}, {start} starts, {c.trials} trials per cell, {c.duration:g} s, {_filter(c)}"
    figs = [
        exp_plots.plot_sweep(cells, "success", "success rate", f"success: {title}", out / "sweep_success.png"),
        exp_plots.plot_sweep(
            cells, "convergence_time_s", "median convergence time (s)", f"convergence: {title}", out / "sweep_time.png"
        ),
    ]
    return _write_results(out, "sweep", cells, figs)


def large_formation(shape: ShapeKind, n: int, spacing: float = 0.5) -> Formation:
    """A triangulated formation of ``n`` agents on ``shape`` targets (Delaunay, k from each distance)."""
    pts = shape_targets(shape, n, spacing)
    return build_formation({"name": f"{shape}-{n}", "agents": n, "targets": pts.tolist()}, f"<{shape} of {n}>")


def large(
    out: Path,
    c: Common,
    sizes: Sequence[int] = (10, 25, 50, 100),
    shapes: Sequence[ShapeKind] = ("grid", "disk", "letter"),
    methods: Sequence[Method] = ("proposed",),
    start: StartKind = "random",
    bar: Bar | None = None,
) -> dict[str, Any]:
    """Large triangulated formations from random starts: convergence time and cost per step against N."""
    groups = []
    labels = {}
    for shape in shapes:
        for n in sizes:
            f = large_formation(shape, n)
            for m in methods:
                g = Group(f"{m}/{shape}/{n}", _spec(f, m, c), start)
                groups.append(g)
                labels[g.name] = {"method": m, "shape": shape, "agents": n, "edges": len(f.edges)}
    meta = {"sizes": list(sizes), "shapes": list(shapes), "methods": list(methods), "start": start}
    by_group = _run(out, "large", meta, groups, c, bar)
    cells = [{"name": g.name, **labels[g.name], "summary": summarize_group(by_group[g.name], g.spec)} for g in groups]
    from simfleet.experiments import plots as exp_plots

    figs = []
    for m in methods:
        mine = [x for x in cells if x["method"] == m]
        figs.append(
            exp_plots.plot_large(mine, f"large formations, {m}, {c.trials} trials each", out / f"large_{m}.png")
        )
    return _write_results(out, "large", cells, figs)
