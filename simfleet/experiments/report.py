"""``triform experiment report DIR``: a markdown report of an experiment folder, with its figures."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from agent.errors import ConfigError

OUTCOMES = ("formed", "out_of_order", "reflected", "folded", "not_formed", "left_domain")


def pct(r: dict[str, Any] | None) -> str:
    """``12.3% [11.7, 12.9]``: a rate with its 95% interval."""
    if not r or r.get("n", 0) == 0:
        return "-"
    return f"{100 * r['rate']:.1f}% [{100 * r['lo']:.1f}, {100 * r['hi']:.1f}]"


def _times(t: dict[str, float] | None) -> str:
    return "-" if not t else f"{t['p50']:.2f} ({t['p10']:.2f}-{t['p90']:.2f})"


def _outcome_cells(s: dict[str, Any]) -> list[str]:
    return [f"{100 * s['outcomes'][o]['rate']:.1f}%" if o in s["outcomes"] else "0%" for o in OUTCOMES]


def _clearance_cells(s: dict[str, Any]) -> str:
    """Trials below clearance, trials with overlapping footprints, deadlock escapes (``-`` before they were kept)."""
    esc = s.get("deadlock_escapes")
    return f"{pct(s.get('below_clearance'))} | {pct(s.get('footprint_overlap'))} | {'-' if esc is None else esc}"


def _settings(exp: dict[str, Any]) -> list[str]:
    skip = {"formation_spec", "command"}
    lines = ["| setting | value |", "|---|---|"]
    lines += [f"| {k} | `{json.dumps(v)}` |" for k, v in exp.items() if k not in skip]
    return lines


def _replay_lines(folder: Path) -> list[str]:
    path = folder / "replay.json"
    if not path.is_file():
        return []
    rep = json.loads(path.read_text())
    lines = [
        "",
        f"Saved failures replayed through `triform sim` (`triform experiment replay`, at most "
        f"{rep['limit_per_group']} per group, stopped after {rep['timeout_s']:g} s):",
        "",
        "| group | replayed | same outcome as the batch | stopped at the timeout |",
        "|---|---|---|---|",
    ]
    lines += [f"| {g} | {t['replayed']} | {t['same']} | {t['timeout']} |" for g, t in rep["groups"].items()]
    return lines


def report_markdown(folder: Path) -> str:
    """The report of ``folder`` (which must hold a ``results.json``)."""
    path = folder / "results.json"
    if not path.is_file():
        raise ConfigError(str(folder), ["no results.json here: not an experiment folder (or the run never finished)"])
    res = json.loads(path.read_text())
    exp = res["experiment"]
    kind = res["kind"]
    out = [f"# Experiment `{folder.name}`: {kind}", ""]
    if exp.get("command"):
        out += ["Produced by:", "", "```", exp["command"], "```", ""]
    out += [*_settings(exp), ""]
    groups = res["groups"]
    if kind == "montecarlo":
        out += [
            "| group | trials | success (95% CI) | " + " | ".join(OUTCOMES) + " | collisions | stuck | unsettled | "
            "convergence s, median (p10-p90) | below clearance | footprint overlaps | deadlock escapes |",
            "|---" * (10 + len(OUTCOMES)) + "|",
        ]
        for g in groups:
            s = g["summary"]
            out.append(
                f"| {g['name']} | {s['trials']} | {pct(s['success'])} | "
                + " | ".join(_outcome_cells(s))
                + f" | {pct(s['collided'])} | {pct(s['stuck'])} | {pct(s.get('unsettled'))} | "
                f"{_times(s['convergence_time_s'])} | {_clearance_cells(s)} |"
            )
        failed = sorted((folder / "failed").glob("*.yaml")) if (folder / "failed").is_dir() else []
        if failed:
            out += [
                "",
                f"{len(failed)} failed trials are saved as scenario files in `failed/`; replay one with "
                f"`triform sim {folder / 'failed' / failed[0].name}`.",
            ]
        out += _replay_lines(folder)
    elif kind == "sweep":
        out += [
            "| method | loss | latency (ms) | trials | success (95% CI) | convergence s, median (p10-p90) | "
            "left domain | collisions | below clearance | footprint overlaps | deadlock escapes |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for g in groups:
            s = g["summary"]
            out.append(
                f"| {g['method']} | {g['loss']:g} | {1000 * g['latency_s']:g} | {s['trials']} | {pct(s['success'])} | "
                f"{_times(s['convergence_time_s'])} | {pct(s['left_domain'])} | {pct(s['collided'])} | "
                f"{_clearance_cells(s)} |"
            )
    elif kind == "large":
        out += [
            "| method | shape | agents | edges | trials | success (95% CI) | convergence s, median (p10-p90) | "
            "collisions | below clearance | footprint overlaps | deadlock escapes | CPU ns per agent-step |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for g in groups:
            s = g["summary"]
            cost = s.get("cpu_ns_per_agent_step")
            out.append(
                f"| {g['method']} | {g['shape']} | {g['agents']} | {g['edges']} | {s['trials']} | "
                f"{pct(s['success'])} | {_times(s['convergence_time_s'])} | {pct(s['collided'])} | "
                f"{_clearance_cells(s)} | {'-' if cost is None else f'{cost:.0f}'} |"
            )
    elif kind == "crosscheck":
        out += [
            "| loss | latency (ms) | batch outcomes (seeds) | batch convergence s (min / p50 / max) | fleet outcome | "
            "fleet convergence s | fleet odometry-to-command latency p50 / p99 (ms) | agree |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for g in groups:
            b, fl = g["batch"], g["fleet"]
            t = b["convergence_time_s"]
            bt = "-" if not t else f"{t['min']:.2f} / {t['p50']:.2f} / {t['max']:.2f}"
            lat = fl.get("latency_s") or {}
            lt = f"{1000 * lat['p50']:.0f} / {1000 * lat['p99']:.0f}" if lat.get("p50") is not None else "-"
            ft = fl.get("convergence_time_s")
            out.append(
                f"| {g['loss']:g} | {1000 * g['latency_s']:g} | "
                + ", ".join(f"{k} {v}" for k, v in b["outcomes"].items())
                + f" | {bt} | {fl.get('outcome')} | {'-' if ft is None else f'{ft:.2f}'} | {lt} | "
                f"{'yes' if g['agree'] else 'NO'} |"
            )
        out += ["", f"Agreement: same outcome, and the fleet's convergence time within the batch's range over its "
                f"seeds widened by {exp['margin_s']:g} s on each side."]  # fmt: skip
    out += [""] + [f"![{Path(f).stem}]({f})" for f in res.get("figures", [])] + [""]
    return "\n".join(out)


def write_report(folder: Path) -> Path:
    """Write ``folder/report.md``; returns its path."""
    dest = folder / "report.md"
    dest.write_text(report_markdown(folder))
    return dest
