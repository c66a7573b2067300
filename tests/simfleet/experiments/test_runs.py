"""Experiments: Monte-Carlo, sweeps, large formations, reports; resuming after an interruption; replays."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agent.errors import ConfigError
from agent.law import min_edge_gap
from simfleet.batch.engine import BatchSpec
from simfleet.batch.run import shutdown_pool
from simfleet.experiments.groups import CsvStream, Group, load_records, run_groups, wilson, write_csv
from simfleet.experiments.replay import replay
from simfleet.experiments.report import report_markdown, write_report
from simfleet.experiments.runs import Common, large, large_formation, load_named_formation, montecarlo, sweep
from simfleet.sim.engine import run_scenario
from simfleet.world.scenario import RobotSpec, load_scenario
from simfleet.world.starts import SHAPE_KINDS, START_KINDS, start_poses, trial_seeds

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(autouse=True)
def _no_worker_processes_left() -> Iterator[None]:
    """run_batch keeps its worker processes between batches; a test ends them."""
    yield
    shutdown_pool()


def test_wilson_interval() -> None:
    r = wilson(0, 50)
    assert r["rate"] == 0.0 and r["lo"] == 0.0 and 0.05 < r["hi"] < 0.08
    r = wilson(81, 100)
    assert r["lo"] < 0.81 < r["hi"]
    np.testing.assert_allclose([r["lo"], r["hi"]], [0.7222, 0.8749], atol=1e-3)


def test_trial_starts_come_from_their_own_seed_and_lie_in_the_domain() -> None:
    f = load_named_formation("hexagon")
    seeds = trial_seeds(3, np.arange(10))
    np.testing.assert_array_equal(trial_seeds(3, np.arange(5, 10)), seeds[5:])
    for kind in START_KINDS:
        poses = start_poses(kind, f, seeds)
        np.testing.assert_array_equal(start_poses(kind, f, seeds[4:6]), poses[4:6])
        assert (min_edge_gap(poses[..., :2], f.law_graph()) > 0).all()
    line = start_poses("line", f, seeds[:1])[0, :, :2]
    d = np.diff(line, axis=0)
    assert np.allclose(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0], 0.0, atol=1e-12)


@pytest.mark.parametrize("shape", SHAPE_KINDS)
def test_large_formations_are_triangulated_from_their_targets(shape: str) -> None:
    f = large_formation(shape, 25)  # type: ignore[arg-type]
    assert f.n_agents == 25 and len(f.triplets) >= 20
    np.testing.assert_allclose(f.edge_distance.min(), 0.5, rtol=0.1)


def test_montecarlo_writes_results_plots_and_replayable_failures(tmp_path: Path) -> None:
    c = Common(trials=24, seed=0, duration=10.0)
    res = montecarlo("hexagon", tmp_path, c, starts=("random",), max_failures=3)
    names = [g["name"] for g in res["groups"]]
    assert names == ["proposed/random", "conventional/random"]
    for g in res["groups"]:
        s = g["summary"]
        assert s["trials"] == 24
        assert s["success"]["lo"] <= s["success"]["rate"] <= s["success"]["hi"]
        assert sum(o["k"] for o in s["outcomes"].values()) == 24
    assert res["groups"][0]["summary"]["success"]["rate"] > res["groups"][1]["summary"]["success"]["rate"]
    assert len((tmp_path / "trials.jsonl").read_text().splitlines()) == 48
    recs = load_records(tmp_path / "trials.jsonl")
    assert all(r.safety and not r.below_clearance and r.footprint_overlaps == 0 for r in recs)
    assert all(r.min_clearance_margin_m is not None and r.min_clearance_margin_m >= 0.0 for r in recs)
    assert sum(r.safety_active_steps for r in recs) > 0
    assert res["experiment"]["safety"]["enabled"] is True
    assert res["groups"][0]["summary"]["below_clearance"]["k"] == 0
    assert len((tmp_path / "trials.csv").read_text().splitlines()) == 49
    for fig in res["figures"]:
        assert (tmp_path / fig).stat().st_size > 10_000
    saved = sorted((tmp_path / "failed").glob("proposed_random-*.yaml"))
    assert 1 <= len(saved) <= 3
    sc = load_scenario(str(saved[0]))
    rec = next(r for r in load_records(tmp_path / "trials.jsonl") if r.group == "proposed/random" and not r.success)
    assert sc.name.endswith(f"trial{rec.trial}")
    ref = run_scenario(sc)
    final = ref.points[-1]
    np.testing.assert_allclose(final, np.array(rec.final_positions), atol=0.02)
    assert sc.expect["proposed"] == rec.outcome
    assert sc.safety.enabled
    md = report_markdown(tmp_path)
    assert "| proposed/random | 24 |" in md and "![outcomes](outcomes.png)" in md
    assert "| below clearance | footprint overlaps | deadlock escapes |" in md
    rep = replay(tmp_path, limit=1, timeout_s=300.0)
    assert rep["groups"]["proposed_random"] == {"replayed": 1, "same": 1, "timeout": 0}
    assert "| proposed_random | 1 | 1 | 0 |" in report_markdown(tmp_path)


def test_an_interrupted_run_keeps_finished_chunks_and_resumes(tmp_path: Path) -> None:
    f = load_named_formation("square")
    g = Group("proposed/random", BatchSpec(formation=f, duration=2.0), "random")
    seen = {"steps": 0}

    def interrupt_after_first_chunk(k: int) -> None:
        seen["steps"] += k
        if seen["steps"] > 12 * g.spec.n_steps:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_groups(tmp_path, [g], 30, seed=1, progress=interrupt_after_first_chunk, chunk=10, workers=1)
    kept = load_records(tmp_path / "trials.jsonl")
    assert [r.trial for r in kept] == list(range(10))
    with (tmp_path / "trials.jsonl").open("a") as fh:
        fh.write('{"group": "proposed/random", "trial": 10, "seed"')  # a line cut short by the interruption
    recs = run_groups(tmp_path, [g], 30, seed=1, chunk=10, workers=1)
    assert [r.trial for r in recs] == list(range(30))
    fresh = run_groups(tmp_path / "again", [g], 30, seed=1, chunk=30, workers=2)
    for a, b in zip(recs, fresh, strict=True):
        assert a.final_positions == b.final_positions and a.outcome == b.outcome


def test_trials_csv_streamed_chunk_by_chunk_is_the_one_written_at_the_end_also_after_a_resume(tmp_path: Path) -> None:
    f = load_named_formation("square")
    g = Group("proposed/random", BatchSpec(formation=f, duration=1.0), "random")

    def streamed(folder: Path, **kw: object) -> tuple[bytes, bytes]:
        csv = CsvStream(folder / "trials.csv")
        recs = run_groups(folder, [g], 30, seed=1, chunk=10, workers=1, on_chunk=lambda _g, r, _p: csv.add(r), **kw)
        csv.close(recs)
        write_csv(folder / "want.csv", recs)
        assert not (folder / "trials.csv.part").exists()
        return (folder / "trials.csv").read_bytes(), (folder / "want.csv").read_bytes()

    got, want = streamed(tmp_path / "fresh")
    assert got == want and got.count(b"\n") == 31
    (tmp_path / "resumed").mkdir()
    with pytest.raises(KeyboardInterrupt):

        def stop(_: int) -> None:
            raise KeyboardInterrupt

        run_groups(tmp_path / "resumed", [g], 30, seed=1, chunk=10, workers=1, progress=stop)
    got, want = streamed(tmp_path / "resumed")  # the chunks before the stop are not streamed again: rewritten
    assert got == want and got.count(b"\n") == 31


def test_meanwhile_runs_once_while_the_worker_processes_run_and_changes_no_record(tmp_path: Path) -> None:
    f = load_named_formation("square")
    g = Group("proposed/random", BatchSpec(formation=f, duration=0.5), "random")
    calls: list[float] = []
    with_side = run_groups(tmp_path / "a", [g], 600, seed=3, chunk=300, workers=2, meanwhile=lambda: calls.append(1))
    alone = run_groups(tmp_path / "b", [g], 600, seed=3, chunk=600, workers=1)
    assert calls == [1]
    assert [(r.trial, r.outcome, r.final_positions) for r in with_side] == [
        (r.trial, r.outcome, r.final_positions) for r in alone
    ]
    assert all(r.wall_s > 0 for r in with_side)


def test_a_folder_holds_one_experiment(tmp_path: Path) -> None:
    montecarlo("square", tmp_path, Common(trials=4, duration=1.0), methods=("proposed",))
    more = montecarlo("square", tmp_path, Common(trials=6, duration=1.0), methods=("proposed",))
    assert more["groups"][0]["summary"]["trials"] == 6
    with pytest.raises(ConfigError, match="different experiment"):
        montecarlo("square", tmp_path, Common(trials=6, duration=2.0), methods=("proposed",))
    again = montecarlo("square", tmp_path, Common(trials=3, duration=2.0, fresh=True), methods=("proposed",))
    assert again["groups"][0]["summary"]["trials"] == 3


def test_the_safety_setting_is_part_of_the_experiment(tmp_path: Path) -> None:
    """Filter on and off are different experiments; the law alone brings pairs below clearance, the filter none."""
    on = montecarlo("hexagon", tmp_path, Common(trials=12, duration=4.0), methods=("proposed",), max_failures=0)
    with pytest.raises(ConfigError, match="safety"):
        montecarlo("hexagon", tmp_path, Common(trials=12, duration=4.0, safety=False), methods=("proposed",))
    off = montecarlo("hexagon", tmp_path / "off", Common(trials=12, duration=4.0, safety=False), methods=("proposed",))
    s_on, s_off = on["groups"][0]["summary"], off["groups"][0]["summary"]
    assert s_on["below_clearance"]["k"] == 0 and s_on["min_clearance_margin_m"] >= 0.0
    assert s_off["below_clearance"]["k"] > 0 and s_off["min_clearance_margin_m"] < 0.0
    assert s_off["deadlock_escapes"] == 0 and s_off["safety_active_share"] == 0.0 < s_on["safety_active_share"]


def test_sweep_grid_and_heatmaps(tmp_path: Path) -> None:
    c = Common(trials=6, duration=3.0)
    res = sweep("square", tmp_path, c, losses=[0.0, 0.5], latencies=[0.0, 0.1])
    cells = res["groups"]
    assert len(cells) == 8
    assert {(x["method"], x["loss"], x["latency_s"]) for x in cells} == {
        (m, lo, la) for m in ("proposed", "conventional") for lo in (0.0, 0.5) for la in (0.0, 0.1)
    }
    assert all(x["latency_steps"] in (0, 10) for x in cells)
    assert {"sweep_success.png", "sweep_time.png"} <= set(res["figures"])
    assert "| proposed | 0.5 | 100 | 6 |" in write_report(tmp_path).read_text()


def test_large_records_cost_per_agent_step(tmp_path: Path) -> None:
    res = large(tmp_path, Common(trials=2, duration=2.0), sizes=(10, 25), shapes=("grid",))
    assert [(x["agents"], x["shape"]) for x in res["groups"]] == [(10, "grid"), (25, "grid")]
    for x in res["groups"]:
        assert x["summary"]["cpu_ns_per_agent_step"] > 0 and x["summary"]["agent_steps"] == 2 * x["agents"] * 200


def test_cli_runs_and_reports_bad_options(tmp_path: Path) -> None:
    triform = [sys.executable, "-m", "triform"]
    ok = subprocess.run(
        [*triform, "experiment", "montecarlo", "square", "--trials", "3", "--duration", "1", "--method", "proposed",
         "--start", "line", "--robot", "unicycle", "--no-safety", "--out", str(tmp_path / "mc")],
        capture_output=True, text=True, timeout=600, cwd=REPO,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    res = json.loads((tmp_path / "mc" / "results.json").read_text())
    assert res["experiment"]["robot"]["model"] == "unicycle"
    assert res["experiment"]["safety"]["enabled"] is False
    assert not any(r.safety for r in load_records(tmp_path / "mc" / "trials.jsonl"))
    assert (tmp_path / "mc" / "report.md").is_file()
    bad = subprocess.run(
        [*triform, "experiment", "montecarlo", "square", "--start", "spiral", "--out", str(tmp_path / "bad")],
        capture_output=True, text=True, timeout=600, cwd=REPO,
    )  # fmt: skip
    assert bad.returncode == 2
    assert "--start: spiral not among random, line, shuffled-line" in bad.stderr
    bad = subprocess.run(
        [*triform, "experiment", "sweep", "square", "--predict", "kalman", "--out", str(tmp_path / "bad")],
        capture_output=True, text=True, timeout=600, cwd=REPO,
    )  # fmt: skip
    assert bad.returncode == 2
    assert bad.stderr.strip() == "error: --predict: kalman not among none, receipt, stamp", bad.stderr


def test_robots_with_bodies_start_outside_their_clearance_and_keep_it(tmp_path: Path) -> None:
    burger = RobotSpec(model="unicycle", v_max=0.22, w_max=2.84, turtlebot3="burger")
    res = montecarlo("disk-10", tmp_path, Common(trials=6, duration=3.0, robot=burger), methods=["proposed"])
    (cell,) = res["groups"]
    recs = load_records(tmp_path / "trials.jsonl")
    assert len(recs) == 6 and all(r.min_clearance_margin_m is not None and r.min_clearance_margin_m >= 0 for r in recs)
    assert all(r.footprint_overlaps == 0 for r in recs) and cell["summary"]["below_clearance"]["k"] == 0
    assert json.loads((tmp_path / "experiment.json").read_text())["robot"]["turtlebot3"] == "burger"
    saved = sorted((tmp_path / "failed").glob("*.yaml"))  # 3 s is too short to form: every trial is kept
    assert len(saved) == 6 and load_scenario(saved[0]).robot == burger  # replayed with the same bodies


def test_an_unknown_body_is_one_error_line(tmp_path: Path) -> None:
    bad = subprocess.run(
        [sys.executable, "-m", "triform", "experiment", "large", "--turtlebot3", "roomba", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=600, cwd=REPO,
    )  # fmt: skip
    assert bad.returncode == 2
    assert bad.stderr.strip() == "error: --turtlebot3: 'roomba' is not one of burger, waffle_pi", bad.stderr


def test_a_sweep_with_prediction_names_it_in_its_groups_and_its_experiment(tmp_path: Path) -> None:
    c = Common(trials=4, duration=2.0)
    res = sweep("square", tmp_path, c, losses=[0.3], latencies=[0.05], methods=["proposed"], predict="stamp",
                predict_cap_s=0.1)  # fmt: skip
    (cell,) = res["groups"]
    assert cell["name"] == "proposed/loss=0.3/latency=0.05/predict=stamp<=0.1"
    meta = json.loads((tmp_path / "experiment.json").read_text())
    assert (meta["predict"], meta["predict_cap_s"]) == ("stamp", 0.1)
    plain = sweep("square", tmp_path / "plain", c, losses=[0.3], latencies=[0.05], methods=["proposed"])
    assert "predict" not in json.loads((tmp_path / "plain" / "experiment.json").read_text())
    assert plain["groups"][0]["name"] == "proposed/loss=0.3/latency=0.05"


@pytest.mark.multiprocess
def test_crosscheck_against_the_multiprocess_runtime(tmp_path: Path) -> None:
    from simfleet.experiments.crosscheck import crosscheck

    res = crosscheck("exp1-square-line", [(0.2, 0.05)], tmp_path, seeds=4, margin_s=1.5, timeout_s=60.0)
    (row,) = res["groups"]
    assert row["fleet"]["outcome"] == "formed"
    assert row["batch"]["outcomes"] == {"formed": 4}
    assert row["batch"]["latency_steps"] == 1
    assert row["agree"], row
    assert "| 0.2 | 50 |" in write_report(tmp_path).read_text()


def test_classify_batch_is_classify_trial_by_trial() -> None:
    from simfleet.experiments.groups import classify_batch
    from simfleet.sim.summary import classify

    f = load_named_formation("hexagon")
    rng = np.random.default_rng(5)
    final = np.concatenate(
        (
            f.targets + rng.normal(0, 0.005, (20, 6, 2)),
            f.targets[rng.permuted(np.tile(np.arange(6), (20, 1)), axis=1)],
            f.targets * np.array([1.0, -1.0]) + rng.normal(0, 0.005, (20, 6, 2)),
            rng.uniform(-1, 1, (40, 6, 2)),
        )
    )
    tol = 0.0232
    conv = rng.random(len(final)) < 0.2
    left = rng.random(len(final)) < 0.1
    want = [classify(p, f, tol, bool(c), bool(lf))[0] for p, c, lf in zip(final, conv, left, strict=True)]
    assert classify_batch(final, f, tol, conv, left) == want
    assert {"formed", "out_of_order", "reflected", "not_formed", "left_domain"} <= set(want)


@pytest.mark.slow
def test_the_documented_hexagon_rates_hold_on_a_fresh_sample(tmp_path: Path) -> None:
    """docs/experiments.md (the law alone): 86.4% [85.7, 87.0] from 10,000 random starts, lines always, conventional
    never."""
    c = Common(trials=2000, seed=7, safety=False)
    res = montecarlo("hexagon", tmp_path, c, starts=("random", "line"), max_failures=0)
    rates = {g["name"]: g["summary"]["success"] for g in res["groups"]}
    assert rates["proposed/random"]["lo"] < 0.87 and rates["proposed/random"]["hi"] > 0.857
    assert rates["proposed/line"]["rate"] == 1.0
    assert rates["conventional/random"]["rate"] < 0.01 and rates["conventional/line"]["rate"] == 0.0
