"""``triform sim``, ``triform reproduce`` and ``triform formation show``: single-process simulation, the paper's
results, and a formation drawn."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from agent.cli import formation_group
from simfleet.sim.summary import Summary
from simfleet.world.scenario import Method, load_scenario

console = Console(width=None if Console().is_terminal else 150)


def _summary_table(s: Summary) -> Table:
    tab = Table(title=f"{s.scenario} ({s.method}, {s.robot_model})", show_header=False)
    rows = [
        ("outcome", s.outcome),
        ("converged", str(s.converged)),
        ("convergence time (s)", "never" if s.convergence_time_s is None else f"{s.convergence_time_s:.2f}"),
        ("final shape error (m)", f"{s.final_shape_error:.4f} (tolerance {s.shape_tolerance_m:.4f})"),
        ("max distance error (m)", f"{s.max_distance_error:.4f}"),
        ("max area error (m^2)", f"{s.max_area_error:.4f}"),
        ("min pair distance (m)", f"{s.min_pair_distance:.3f}"),
        ("simulated (s)", f"{s.duration_s:.2f}"),
    ]
    if s.min_clearance_margin_m is not None:
        rows.append(("min clearance margin (m)", f"{s.min_clearance_margin_m:+.4f} (clearance {s.clearance_m:.3f})"))
        rows.append(("footprint overlaps (pairs)", str(s.footprint_overlaps)))
    if s.safety_enabled:
        rows.append(
            (
                "safety filter",
                f"active {s.safety_active_steps} agent-steps, infeasible {s.safety_infeasible_steps}, "
                f"deadlock escapes {s.deadlock_escapes}",
            )
        )
    else:
        rows.append(("safety filter", "off"))
    if s.move_path_m is not None:
        during = "never formed" if s.move_max_shape_error_m is None else f"{s.move_max_shape_error_m:.4f}"
        rows.append(("moved along (m)", f"{s.move_path_m:.3f}"))
        rows.append(("max shape error while moving (m)", during))
        rows.append(("max centroid lag behind the leader (m)", f"{s.move_max_centroid_lag_m:.4f}"))
    extra = s.model_extra or {}
    for v in extra.get("versions", []):
        formed = f"formed {v['convergence_time_s']:.2f} s after" if v.get("converged") else "not formed"
        span = f"from {v['from_s']:.2f} s" if v["version"] else "from the start"
        rows.append((f"version {v['version']}: {v['formation']}", f"{span}, {formed}"))
    for k, v in rows:
        tab.add_row(k, v)
    return tab


def register(app: typer.Typer) -> None:
    @app.command("sim")
    def sim(
        scenario: Annotated[str, typer.Argument(help="a scenario file, or the name of one in configs/scenarios")],
        method: Annotated[Method | None, typer.Option(help="override the scenario's method")] = None,
        out: Annotated[Path | None, typer.Option(help="output folder (default runs/<scenario>-<method>)")] = None,
        progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
        safety: Annotated[
            bool | None,
            typer.Option("--safety/--no-safety", help="the safety filter on or off (default: the scenario's, on)"),
        ] = None,
    ) -> None:
        """Run SCENARIO in one process; write summary.json, trajectory.npz and trajectory.png."""
        from simfleet.sim.engine import run_with_progress, summarize_run
        from simfleet.sim.summary import write_run_outputs

        sc = load_scenario(scenario)
        if method is not None:
            sc = sc.with_method(method)
        if safety is not None:
            sc = sc.with_safety(safety)
        res = run_with_progress(sc, show=progress)
        s = summarize_run(res)
        dest = out or Path("runs") / f"{sc.name}-{sc.method}"
        write_run_outputs(dest, s, res.final_formation, res.t, res.points, res.pose)
        console.print(_summary_table(s))
        for note in res.notes:
            console.print(f"[yellow]{note}[/yellow]")
        console.print(f"wrote {dest}/summary.json, trajectory.npz, trajectory.png")

    @app.command("reproduce")
    def reproduce(
        out: Annotated[Path, typer.Option(help="output folder")] = Path("runs/reproduce"),
        progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
        safety: Annotated[
            bool,
            typer.Option("--safety/--no-safety", help="add the proposed method with the safety filter beside the law"),
        ] = True,
    ) -> None:
        """Every paper scenario with both methods as published (and the filter beside): a table and OUT/report.md."""
        from simfleet.sim.reproduce import report_markdown, run_all

        rows = run_all(out, progress, safety)
        tab = Table(title="the paper's scenarios")
        for col in ("scenario", "method", "outcome", "paper", "agrees", "t conv (s)", "shape err (m)", "min pair (m)"):
            tab.add_column(col)
        for r in rows:
            s = r.summary
            agree = {None: "", True: "yes", False: "[red]no[/red]"}[r.agrees]
            tab.add_row(
                r.scenario.name,
                r.variant,
                s.outcome,
                r.paper_text,
                agree,
                "never" if s.convergence_time_s is None else f"{s.convergence_time_s:.2f}",
                f"{s.final_shape_error:.4f}",
                f"{s.min_pair_distance:.3f}",
            )
        console.print(tab)
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.md").write_text(report_markdown(rows, out))
        console.print(f"wrote {out}/report.md")

    @formation_group(app).command("show")
    def show(
        file: Annotated[Path, typer.Argument(help="a formation YAML file")],
        out: Annotated[Path | None, typer.Option(help="PNG to write (default: FILE with .png)")] = None,
    ) -> None:
        """Draw the target of FILE with its edges and triplets to a PNG."""
        from agent.formation import load_formations
        from simfleet.sim.plots import plot_formation

        forms = load_formations(file)
        for n, f in enumerate(forms):
            dest = out or file.with_suffix(".png")
            if len(forms) > 1:
                dest = dest.with_name(f"{dest.stem}-{n + 1}{dest.suffix}")
            plot_formation(f, dest)
            typer.echo(f"wrote {dest}")
