"""``triform experiment montecarlo|sweep|large|report``: experiments at scale on the batch simulator."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from agent.cli import formation_group
from agent.defaults import PAPER_ROBOT, ROBOT_MODELS, STALE_AFTER_S
from agent.errors import ConfigError
from simfleet.world.scenario import Method, RobotSpec

console = Console(width=None if Console().is_terminal else 150)


class _RichBar:
    """The runs' progress (in trial-steps) on a rich progress bar."""

    def __init__(self, progress: Progress, label: str) -> None:
        self.progress = progress
        self.task = progress.add_task(label, total=None)

    def total(self, n: int) -> None:
        self.progress.update(self.task, total=n)

    def advance(self, k: int) -> None:
        self.progress.advance(self.task, k)


def _prestart(trials: int, workers: int | None, cluster: str | None) -> None:
    """Fork a local batch's worker processes first thing, so that they load the kernels while this process imports
    and prepares the rest (:func:`simfleet.batch.run.prestart`; nothing when the batch would not fork them)."""
    if cluster is None:
        from simfleet.batch.run import prestart

        prestart(trials, workers)


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("trial-steps"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )


def _floats(text: str, name: str) -> list[float]:
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(name, [f"expected comma-separated numbers, got {text!r}"]) from None
    if not vals:
        raise ConfigError(name, ["give at least one value"])
    return vals


def _choices(text: str, name: str, allowed: tuple[str, ...]) -> list[Any]:
    vals = [x.strip() for x in text.split(",") if x.strip()]
    bad = [v for v in vals if v not in allowed]
    if bad or not vals:
        raise ConfigError(name, [f"{', '.join(bad) or 'nothing'} not among {', '.join(allowed)}"])
    return vals


def _methods(text: str) -> list[Method]:
    if text == "both":
        return ["proposed", "conventional"]
    return _choices(text, "--method", ("proposed", "conventional"))


def _robot(model: str, L: float, v_max: float | None, w_max: float | None, body: str | None = None) -> RobotSpec:
    if model not in ("holonomic", "unicycle"):
        raise ConfigError("--robot", [f"{model!r} is not holonomic or unicycle"])
    if body is not None and body not in ROBOT_MODELS:
        raise ConfigError("--turtlebot3", [f"{body!r} is not one of {', '.join(ROBOT_MODELS)}"])
    return RobotSpec(model=model, L=L, v_max=v_max, w_max=w_max, turtlebot3=body)


def _command() -> str:
    return "triform " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _table(res: dict[str, Any], title: str) -> Table:
    from simfleet.experiments.report import pct

    tab = Table(title=title)
    for col in (
        "group",
        "trials",
        "success (95% CI)",
        "reflected",
        "collisions",
        "stuck",
        "unsettled",
        "left domain",
        "t conv p50 (s)",
        "below clearance",
        "overlaps",
    ):
        tab.add_column(col)
    for g in res["groups"]:
        s = g["summary"]
        t = s["convergence_time_s"]
        tab.add_row(
            g["name"],
            str(s["trials"]),
            pct(s["success"]),
            pct(s["reflected"]),
            pct(s["collided"]),
            pct(s["stuck"]),
            pct(s.get("unsettled")),
            pct(s["left_domain"]),
            "-" if not t else f"{t['p50']:.2f}",
            pct(s.get("below_clearance")),
            pct(s.get("footprint_overlap")),
        )
    return tab


def _finish(res: dict[str, Any], out: Path, title: str) -> None:
    from simfleet.experiments.report import write_report

    console.print(_table(res, title))
    report = write_report(out)
    console.print(f"wrote {out}/results.json, trials.jsonl, trials.csv, {', '.join(res['figures'])}, {report.name}")


Trials = Annotated[int, typer.Option(min=1, help="trials per group (method x start, or grid cell)")]
Seed = Annotated[int, typer.Option(help="experiment seed: trial t's start comes from (seed, t) alone")]
Duration = Annotated[float, typer.Option(min=0.01, help="simulated seconds per trial")]
Dt = Annotated[float, typer.Option(min=1e-4, max=1.0, help="output and control step (s)")]
Order = Annotated[int, typer.Option(min=1, max=2, help="substeps: 1 explicit Euler (fast), 2 Heun")]
RobotOpt = Annotated[str, typer.Option(help="holonomic | unicycle")]
LOpt = Annotated[float, typer.Option("--L", min=1e-4, help="unicycle control-point offset (m)")]
VMax = Annotated[float | None, typer.Option(help="unicycle |v| limit (m/s); none = no saturation")]
WMax = Annotated[float | None, typer.Option(help="unicycle |w| limit (rad/s); none = no saturation")]
BodyOpt = Annotated[
    str | None,
    typer.Option(
        "--turtlebot3",
        help="burger | waffle_pi: the robots have that model's body (clearance 2 (footprint + L) + margin, starts "
        "apart by more); none = the paper's point robots",
    ),
]
Workers = Annotated[int | None, typer.Option(help="threads (default NUMBA_NUM_THREADS, i.e. the CPU count)")]
ClusterOpt = Annotated[
    str | None,
    typer.Option(
        "--cluster",
        help="run the trials on this Dask scheduler (tcp://HOST:PORT), or 'local' for a cluster "
        "of this machine's processes; the same results as without",
    ),
]
Fresh = Annotated[bool, typer.Option(help="discard the folder's earlier results instead of resuming")]
SafetyOpt = Annotated[
    bool,
    typer.Option("--safety/--no-safety", help="the safety filter (agent.safety) on every robot, or the law alone"),
]


def register(app: typer.Typer) -> None:
    exp = typer.Typer(help="Experiments at scale on the batch simulator (results resume after an interruption).",
                      no_args_is_help=True)  # fmt: skip

    @exp.command("montecarlo")
    def montecarlo(
        formation: Annotated[str, typer.Argument(help="a formation file, or a name in configs/formations")],
        trials: Trials = 1000,
        method: Annotated[str, typer.Option(help="proposed | conventional | both")] = "both",
        start: Annotated[str, typer.Option(help="random | line | shuffled-line (or a comma list)")] = "random",
        robot: RobotOpt = "holonomic",
        out: Annotated[Path | None, typer.Option(help="folder (default runs/experiments/montecarlo-FORMATION)")] = None,
        seed: Seed = 0,
        duration: Duration = 30.0,
        dt: Dt = 0.01,
        order: Order = 1,
        loss: Annotated[float, typer.Option(help="packet loss probability per message")] = 0.0,
        latency: Annotated[float, typer.Option(help="link latency (s)")] = 0.0,
        noise: Annotated[float, typer.Option(help="measurement noise standard deviation (m)")] = 0.0,
        predict: Annotated[
            str, typer.Option(help="latency compensation: none | receipt (age since arrival) | stamp (since sending)")
        ] = "none",
        predict_cap: Annotated[
            float, typer.Option(help="longest age (s) a held position is predicted by")
        ] = STALE_AFTER_S,
        L: LOpt = PAPER_ROBOT.L,
        v_max: VMax = None,
        w_max: WMax = None,
        turtlebot3: BodyOpt = None,
        max_failures: Annotated[int, typer.Option(help="failed trials saved as scenario files, per group")] = 50,
        workers: Workers = None,
        fresh: Fresh = False,
        safety: SafetyOpt = True,
        cluster: ClusterOpt = None,
    ) -> None:
        """Success rate, outcomes, convergence times, reflections, collisions and stuck runs over many trials."""
        _prestart(trials, workers, cluster)
        from simfleet.batch.spec import PREDICTIONS, NetworkSpec
        from simfleet.experiments.runs import Common
        from simfleet.experiments.runs import montecarlo as run
        from simfleet.world.starts import START_KINDS

        starts = _choices(start, "--start", START_KINDS)
        (prediction,) = _choices(predict, "--predict", PREDICTIONS)[:1]
        robot_spec = _robot(robot, L, v_max, w_max, turtlebot3)
        c = Common(trials, seed, duration, dt, order, robot_spec, workers, fresh, _command(), safety, cluster)
        dest = out or Path("runs") / "experiments" / f"montecarlo-{Path(formation).stem}"
        with _progress() as p:
            net = NetworkSpec(latency, loss, noise, predict=prediction, predict_cap_s=predict_cap)
            res = run(formation, dest, c, _methods(method), starts, net, max_failures,
                      _RichBar(p, f"montecarlo {Path(formation).stem}"))  # fmt: skip
        _finish(res, dest, f"montecarlo: {Path(formation).stem}, {robot}")

    @exp.command("sweep")
    def sweep(
        formation: Annotated[str, typer.Argument(help="a formation file, or a name in configs/formations")],
        loss: Annotated[str, typer.Option(help="comma-separated packet loss probabilities")] = "0,0.1,0.2,0.4",
        latency: Annotated[str, typer.Option(help="comma-separated latencies (s)")] = "0,0.05,0.1,0.2",
        trials: Trials = 200,
        method: Annotated[str, typer.Option(help="proposed | conventional | both")] = "both",
        start: Annotated[str, typer.Option(help="random | line | shuffled-line")] = "random",
        noise: Annotated[float, typer.Option(help="measurement noise standard deviation (m)")] = 0.0,
        predict: Annotated[
            str, typer.Option(help="latency compensation: none | receipt (age since arrival) | stamp (since sending)")
        ] = "none",
        predict_cap: Annotated[
            float, typer.Option(help="longest age (s) a held position is predicted by")
        ] = STALE_AFTER_S,
        robot: RobotOpt = "holonomic",
        out: Annotated[Path | None, typer.Option(help="folder (default runs/experiments/sweep-FORMATION)")] = None,
        seed: Seed = 0,
        duration: Duration = 30.0,
        dt: Dt = 0.01,
        order: Order = 1,
        L: LOpt = PAPER_ROBOT.L,
        v_max: VMax = None,
        w_max: WMax = None,
        turtlebot3: BodyOpt = None,
        workers: Workers = None,
        fresh: Fresh = False,
        safety: SafetyOpt = True,
        cluster: ClusterOpt = None,
    ) -> None:
        """The loss x latency grid for each method: results.json, a CSV and heatmaps."""
        from simfleet.batch.spec import PREDICTIONS
        from simfleet.experiments.runs import Common
        from simfleet.experiments.runs import sweep as run
        from simfleet.world.starts import START_KINDS

        (start_kind,) = _choices(start, "--start", START_KINDS)[:1]
        (prediction,) = _choices(predict, "--predict", PREDICTIONS)[:1]
        robot_spec = _robot(robot, L, v_max, w_max, turtlebot3)
        c = Common(trials, seed, duration, dt, order, robot_spec, workers, fresh, _command(), safety, cluster)
        dest = out or Path("runs") / "experiments" / f"sweep-{Path(formation).stem}"
        with _progress() as p:
            res = run(formation, dest, c, _floats(loss, "--loss"), _floats(latency, "--latency"), _methods(method),
                      start_kind, noise, _RichBar(p, f"sweep {Path(formation).stem}"), prediction,
                      predict_cap)  # fmt: skip
        _finish(res, dest, f"sweep: {Path(formation).stem}, {robot}")

    @exp.command("large")
    def large(
        sizes: Annotated[str, typer.Option(help="comma-separated numbers of agents")] = "10,25,50,100",
        shapes: Annotated[str, typer.Option(help="grid, disk, letter (comma list)")] = "grid,disk,letter",
        trials: Trials = 20,
        method: Annotated[str, typer.Option(help="proposed | conventional | both")] = "proposed",
        out: Annotated[Path, typer.Option(help="folder")] = Path("runs/experiments/large"),
        seed: Seed = 0,
        duration: Duration = 60.0,
        dt: Dt = 0.01,
        order: Order = 1,
        robot: RobotOpt = "holonomic",
        L: LOpt = PAPER_ROBOT.L,
        v_max: VMax = None,
        w_max: WMax = None,
        turtlebot3: BodyOpt = None,
        workers: Workers = None,
        fresh: Fresh = False,
        safety: SafetyOpt = True,
        cluster: ClusterOpt = None,
    ) -> None:
        """Triangulated formations of many agents from random starts: convergence time and cost per step vs N."""
        _prestart(trials, workers, cluster)
        from simfleet.experiments.runs import Common
        from simfleet.experiments.runs import large as run
        from simfleet.world.starts import SHAPE_KINDS

        ns = [int(x) for x in _floats(sizes, "--sizes")]
        robot_spec = _robot(robot, L, v_max, w_max, turtlebot3)
        c = Common(trials, seed, duration, dt, order, robot_spec, workers, fresh, _command(), safety, cluster)
        with _progress() as p:
            res = run(out, c, ns, _choices(shapes, "--shapes", SHAPE_KINDS), _methods(method), "random",
                      _RichBar(p, "large formations"))  # fmt: skip
        _finish(res, out, "large formations")

    @exp.command("crosscheck")
    def crosscheck(
        scenario: Annotated[str, typer.Argument(help="a scenario that triform fleet up runs (file or name)")],
        points: Annotated[str, typer.Option(help="loss:latency pairs, comma separated")] = "0:0,0.2:0.05,0.4:0.1",
        seeds: Annotated[int, typer.Option(min=1, help="batch trials (loss seeds) per point")] = 20,
        margin: Annotated[float, typer.Option(min=0.0, help="allowed convergence-time margin (s)")] = 1.5,
        timeout: Annotated[float, typer.Option(min=1.0, help="fleet run timeout and batch duration (s)")] = 60.0,
        out: Annotated[Path | None, typer.Option(help="folder (default runs/experiments/crosscheck-SCENARIO)")] = None,
    ) -> None:
        """A few (loss, latency) points through the multi-process runtime and the batch simulator, side by side."""
        from simfleet.experiments.crosscheck import crosscheck as run
        from simfleet.experiments.report import write_report

        pairs = []
        for item in points.split(","):
            lo, _, la = item.partition(":")
            vals = _floats(f"{lo},{la}", "--points")
            if len(vals) != 2:
                raise ConfigError("--points", [f"{item!r} is not loss:latency"])
            pairs.append((vals[0], vals[1]))
        dest = out or Path("runs") / "experiments" / f"crosscheck-{Path(scenario).stem}"
        with console.status(f"cross-check of {scenario} at {len(pairs)} points (fleet runs take real time)"):
            res = run(scenario, pairs, dest, seeds, margin, timeout)
        for g in res["groups"]:
            t = g["batch"]["convergence_time_s"]
            median = "-" if not t else f"{t['p50']:.2f}"
            console.print(
                f"loss {g['loss']:g}, latency {g['latency_s']:g} s: batch {g['batch']['outcomes']} median t {median} s;"
                f" fleet {g['fleet']['outcome']} t {g['fleet']['convergence_time_s']}; agree: {g['agree']}"
            )
        console.print(f"wrote {write_report(dest)}")

    @exp.command("replay")
    def replay(
        folder: Annotated[Path, typer.Argument(help="a Monte-Carlo experiment folder")],
        limit: Annotated[int, typer.Option(min=1, help="saved failures replayed per group")] = 20,
        timeout: Annotated[float, typer.Option(min=1.0, help="seconds before a replay is stopped")] = 120.0,
        again: Annotated[bool, typer.Option(help="replay files that were replayed before, too")] = False,
    ) -> None:
        """Rerun FOLDER's saved failed trials through `triform sim` and compare their outcomes with the batch's."""
        from simfleet.experiments.replay import replay as run
        from simfleet.experiments.report import write_report

        with console.status(f"replaying {folder}/failed through triform sim"):
            res = run(folder, limit, timeout, again)
        for g, t in res["groups"].items():
            console.print(f"{g}: {t['same']}/{t['replayed']} same outcome, {t['timeout']} stopped at {timeout:g} s")
        console.print(f"wrote {folder}/replay.json, {write_report(folder)}")

    @exp.command("warmup")
    def warmup() -> None:
        """Compile every batch kernel now (numba caches them), so that the first experiment does not wait for it."""
        import time

        from simfleet.batch.kernels.layout import _cache_folder
        from simfleet.batch.warm import ensure_compiled, to_stderr

        t0 = time.perf_counter()
        kernels = ensure_compiled(to_stderr)
        for k in kernels:
            console.print(f"{k.name}: {'compiled' if k.compiled else 'loaded'} in {k.seconds:.2f} s")
        fresh = sum(k.compiled for k in kernels)
        console.print(f"{len(kernels)} batch kernels ready in {time.perf_counter() - t0:.1f} s ({fresh} compiled, "
                      f"{len(kernels) - fresh} from the cache at {_cache_folder()})")  # fmt: skip

    @exp.command("worker")
    def worker(
        scheduler: Annotated[str, typer.Argument(help="the Dask scheduler's address (tcp://HOST:PORT)")],
        nworkers: Annotated[int, typer.Option(min=1, help="worker processes (one per core is the batch's choice)")] = 1,
    ) -> None:
        """Serve a Dask scheduler as a batch worker that computes the same bits as `triform experiment` here (numpy's
        CPU dispatch pinned, kernels compiled ahead); runs until stopped."""
        import os

        from simfleet.batch.cluster import require_distributed, worker_command
        from simfleet.batch.warm import ensure_compiled, to_stderr

        require_distributed()
        ensure_compiled(to_stderr)
        cmd = worker_command(scheduler, nworkers)
        os.execv(cmd[0], cmd)  # the environment (numpy's pin) goes with it

    @exp.command("report")
    def report(folder: Annotated[Path, typer.Argument(help="an experiment folder")]) -> None:
        """Write FOLDER/report.md: the settings, a table of the results and the figures."""
        from simfleet.experiments.report import write_report

        console.print(f"wrote {write_report(folder)}")

    app.add_typer(exp, name="experiment")

    @formation_group(app).command("tune")
    def tune(
        file: Annotated[Path, typer.Argument(help="a formation file")],
        out: Annotated[Path, typer.Option(help="the tuned formation file to write")],
        trials: Annotated[int, typer.Option(min=10, help="random starts per candidate in the search")] = 300,
        final_trials: Annotated[int, typer.Option(min=10, help="fresh starts measuring the file and the best")] = 2000,
        time_bound: Annotated[float, typer.Option(min=0.1, help="success = formed within this many seconds")] = 30.0,
        gains: Annotated[str, typer.Option(help="gain factors tried on the best structure")] = "0.5,2,4",
        start: Annotated[str, typer.Option(help="random | line | shuffled-line")] = "random",
        robot: RobotOpt = "holonomic",
        L: LOpt = PAPER_ROBOT.L,
        v_max: VMax = None,
        w_max: WMax = None,
        turtlebot3: BodyOpt = None,
        seed: Seed = 0,
        dt: Dt = 0.01,
        workers: Workers = None,
        cluster: ClusterOpt = None,
    ) -> None:
        """Choose FILE's triplets, extra edges and gains for success from random starts; write OUT with a table."""
        from agent.formation import load_formation
        from simfleet.batch.cluster import open_cluster
        from simfleet.experiments import tune as tuning
        from simfleet.world.starts import START_KINDS

        kind = _choices(start, "--start", START_KINDS)[0]
        base = load_formation(file)
        with open_cluster(cluster) as cl, _progress() as p:
            setup = tuning.Setup(
                _robot(robot, L, v_max, w_max, turtlebot3), time_bound, dt, kind, seed, workers, cluster=cl
            )
            bar = _RichBar(p, f"tuning {file.stem}")
            res = tuning.tune(base, setup, trials, final_trials, _floats(gains, "--gains"), bar.advance, bar.total)
        tab = Table(title=f"{file.stem}: success within {time_bound:g} s from {kind} starts (fresh starts)")
        for col in ("formation", "edges", "triplets", "success (95% CI)", "t conv p50 (s)", "trials < delta"):
            tab.add_column(col)
        for row in tuning.table_rows(res):
            tab.add_row(*row)
        console.print(tab)
        tuning.write_tuned(res, out, _command(), setup)
        console.print(f"wrote {out}" + ("" if res.improved else " (no candidate did better: the file's own formation)"))
