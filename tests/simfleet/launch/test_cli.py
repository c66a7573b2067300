"""``fleet up``'s inputs: fleet files or scenarios, fault overrides, the single-process twin; one real ``fleet up``."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agent.errors import ConfigError, TriformError
from agent.fleetfile import build_fleet
from agent.metrics import shape_error, shape_tolerance
from simfleet.launch.cli import resolve_fleet, sim_twin, with_backend, with_faults
from simfleet.launch.processes import REPO_ROOT, child_env
from simfleet.world.scenario import load_scenario

CONFIGS = REPO_ROOT / "configs"


def scenario_outside_the_repository(root: Path) -> Path:
    """Experiment 1's scenario in ``root/scenarios/``, its formation given relative to the file (``shapes/``)."""
    (root / "scenarios" / "shapes").mkdir(parents=True)
    shutil.copy(CONFIGS / "formations" / "square.yaml", root / "scenarios" / "shapes" / "sq.yaml")
    text = (CONFIGS / "scenarios" / "exp1-square-line.yaml").read_text()
    text = text.replace("formation: ../formations/square.yaml", "formation: shapes/sq.yaml")
    text = text.replace("name: exp1-square-line", "name: square-elsewhere")
    path = root / "scenarios" / "square-elsewhere.yaml"
    path.write_text(text)
    return path


def test_a_fleet_file_is_taken_as_is() -> None:
    f = resolve_fleet("exp1-square-line")
    assert f.name == "square" and f.spec.scenario == "exp1-square-line"
    assert f.limits("tb3_0") == (0.2, 0.9)


def test_a_holonomic_scenario_becomes_its_unicycle_fleet_with_the_papers_limits() -> None:
    f = resolve_fleet("fig6-hexagon-line")
    sc = load_scenario("fig6-hexagon-line")
    assert f.robot_names == [f"tb3_{i}" for i in range(6)] and f.spec.scenario == "fig6-hexagon-line"
    np.testing.assert_allclose(f.start_pose, sc.start_pose)
    assert (f.spec.control.L, f.limits("tb3_0")) == (0.05, (0.2, 0.9))
    assert f.name.isidentifier()


def test_unknown_names_say_where_they_were_looked_for() -> None:
    with pytest.raises(ConfigError, match="neither a file, nor a fleet in configs/fleets, nor a scenario"):
        resolve_fleet("no-such-thing")
    with pytest.raises(ConfigError, match="neither a file"):
        resolve_fleet("no/such/file.yaml")


def test_a_path_is_a_fleet_file_when_it_holds_robots_and_a_scenario_otherwise() -> None:
    by_name = resolve_fleet("exp1-square-line")
    fleet = resolve_fleet(str(CONFIGS / "fleets" / "exp1-square-line.yaml"))
    scenario = resolve_fleet(str(CONFIGS / "scenarios" / "exp1-square-line.yaml"))
    assert by_name.name == fleet.name == "square" and fleet.source.endswith("fleets/exp1-square-line.yaml")
    assert scenario.name == "exp1_square_line" and scenario.source.endswith("exp1-square-line.yaml (as a fleet)")
    np.testing.assert_allclose(scenario.start_pose, load_scenario("exp1-square-line").start_pose)
    np.testing.assert_allclose(scenario.start_pose, fleet.start_pose)
    assert resolve_fleet("fig3-hexagon-scattered").spec.scenario == "fig3-hexagon-scattered"
    hexagon = resolve_fleet(str(CONFIGS / "scenarios" / "fig3-hexagon-scattered.yaml"))
    np.testing.assert_allclose(hexagon.start_pose, resolve_fleet("fig3-hexagon-scattered").start_pose)


def test_a_scenario_outside_the_repository_finds_its_formation_beside_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = scenario_outside_the_repository(tmp_path / "elsewhere")
    monkeypatch.chdir(tmp_path)
    f = resolve_fleet(str(path))
    assert f.spec.scenario == "square-elsewhere" and f.robot_names == [f"tb3_{i}" for i in range(4)]
    np.testing.assert_allclose(f.formation.targets, resolve_fleet("exp1-square-line").formation.targets)
    monkeypatch.chdir(path.parent)
    assert resolve_fleet(path.name).spec.scenario == "square-elsewhere"


def test_a_backend_drives_the_fleet_of_a_scenario_given_by_path(tmp_path: Path) -> None:
    f = with_backend(resolve_fleet(str(scenario_outside_the_repository(tmp_path))), "ros2dds")
    assert [r.backend for r in f.spec.robots] == ["ros2dds"] * 4 and not f.spec.network.emulated
    assert f.spec.scenario == "square-elsewhere"


def test_robots_fleet_keeps_each_robots_own_backend() -> None:
    from agent.fleetfile import build_fleet

    fleet = resolve_fleet("exp1-square-line")
    data = fleet.spec.model_dump(mode="json", by_alias=True)
    data["formation"] = fleet.formation.to_spec()
    for r, backend in zip(data["robots"], ["dds", "dds", "rclpy", "rclpy"], strict=True):
        r["backend"] = backend
    f = with_backend(build_fleet(data, fleet.source), "fleet")
    assert [r.backend for r in f.spec.robots] == ["dds", "dds", "rclpy", "rclpy"] and not f.spec.network.emulated


def test_a_file_that_is_neither_names_itself_and_the_problem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nformation: square\n")
    with pytest.raises(ConfigError, match=re.escape(f"{bad}: start: Field required")):
        resolve_fleet(str(bad))
    bad.write_text("robots: [\n")
    with pytest.raises(TriformError, match=re.escape(f"{bad}: not valid YAML")):
        resolve_fleet(str(bad))


def test_fault_overrides_replace_the_default_link_and_are_validated() -> None:
    f = with_faults(resolve_fleet("exp1-square-line"), 0.2, 0.05, 0.01)
    d = f.spec.network.default
    assert (d.loss, d.latency_s, d.jitter_s) == (0.2, 0.05, 0.01)
    assert resolve_fleet("exp1-square-line").spec.network.default.loss == 0.0
    with pytest.raises(ConfigError, match=r"network\.default\.loss"):
        with_faults(resolve_fleet("exp1-square-line"), 1.5, None, None)


def test_the_sim_twin_of_the_square_fleet_forms_the_square() -> None:
    f = resolve_fleet("exp1-square-line")
    twin = sim_twin(f, 30.0)
    assert float(shape_error(twin.points[-1], f.formation.targets)) < shape_tolerance(f.formation.targets)


def test_the_sim_twin_keeps_the_fleets_bodies_and_safety_settings() -> None:
    data = resolve_fleet("exp1-square-line").as_data()
    for r in data["robots"][1:]:
        r["model"] = "waffle_pi"
    data["safety"]["margin_m"] = 0.04
    f = build_fleet(data, "t")
    twin = sim_twin(f, 1.0)
    assert twin.safety and twin.scenario.safety.margin_m == 0.04
    assert twin.scenario.clearance == pytest.approx(f.clearance("tb3_1", "tb3_2"))  # the larger body for all
    data["safety"]["enabled"] = False
    assert not sim_twin(build_fleet(data, "t"), 1.0).safety


@pytest.mark.multiprocess
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_fleet_up_runs_a_scenario_given_by_path_outside_the_repository(tmp_path: Path) -> None:
    path = scenario_outside_the_repository(tmp_path / "elsewhere")
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "triform", "fleet", "up", str(path), "--robots", "sim", "--no-progress"]
    cmd += ["--out", str(out), "--timeout", "90"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240, cwd=tmp_path, env=child_env())
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["scenario"] == "square-elsewhere" and s["converged"] and s["stopped_because"] == "formation held"
    assert s["messages"]["complete"]
    assert r.stdout.startswith("square-elsewhere: formed")


def fleet_up_cli(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "triform", "fleet", "up", *args, "--no-progress"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=REPO_ROOT, env=child_env())


def one_error_line(r: subprocess.CompletedProcess[str]) -> str:
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


def test_an_output_folder_that_cannot_be_made_is_one_error_line_before_anything_starts(tmp_path: Path) -> None:
    line = one_error_line(fleet_up_cli("exp1-square-line", "--out", "/dev/null/x"))
    assert line == "error: --out: /dev/null/x: cannot make this folder: Not a directory"
    (tmp_path / "file").write_text("")
    line = one_error_line(fleet_up_cli("exp1-square-line", "--out", str(tmp_path / "file" / "run")))
    assert line.endswith("cannot make this folder: Not a directory")


@pytest.mark.parametrize(
    ("router", "message"),
    [
        ("nonsense", "'nonsense' is not a Zenoh endpoint"),
        ("tcp/999.1.1.1:7447", "999.1.1.1 is not an IPv4 address"),
        ("tcp/127.0.0.1:70000", "a port from 1 to 65535"),
    ],
)
def test_an_invalid_router_endpoint_is_one_error_line(tmp_path: Path, router: str, message: str) -> None:
    line = one_error_line(fleet_up_cli("exp1-square-line", "--out", str(tmp_path), "--router", router))
    assert line.startswith("error: --router: ") and message in line
    assert not (tmp_path / "logs").exists()


@pytest.mark.multiprocess
def test_a_router_address_not_on_this_machine_fails_as_soon_as_the_router_dies(tmp_path: Path) -> None:
    """The router cannot bind and exits at once: that is the error, not a 90 s wait for a connection (a connect
    to an address elsewhere may be answered by whatever lies on the way)."""
    r = fleet_up_cli("exp1-square-line", "--out", str(tmp_path), "--router", "tcp/192.0.2.1:7447", timeout_s=45.0)
    line = one_error_line(r)
    assert line.startswith("error: router (pid ") and "exited with code 2" in line, line
    assert "cannot open the router" in line and "192.0.2.1:7447" in line
    assert list(json.loads((tmp_path / "logs" / "pids.json").read_text())) == ["router"]


def test_a_fleet_that_does_not_fit_in_memory_is_refused_with_its_numbers() -> None:
    from simfleet.errors import FleetError
    from simfleet.launch.cli import check_fleet_fits

    check_fleet_fits(4, True, available_mb=2000.0)
    with pytest.raises(FleetError) as err:
        check_fleet_fits(1000, True, available_mb=21_000.0)
    assert str(err.value).startswith("1000 robots need 3002 processes of about 120 MB each, 351.8 GB, and this machine")
    assert "20.5 GB available" in str(err.value)
    with pytest.raises(FleetError, match="4 robots need 13 processes"):
        check_fleet_fits(4, False, available_mb=500.0)


def test_a_fleet_that_would_starve_the_cores_is_refused_with_its_numbers() -> None:
    from simfleet.errors import FleetError
    from simfleet.launch.cli import check_fleet_fits

    check_fleet_fits(48, True, available_mb=64_000.0, pack=6, cores=2)  # 1.7 cores of 2
    with pytest.raises(FleetError, match=r"^100 robots need at least 3\.5 cores \(3\.5% of a core each.*has 2: "):
        check_fleet_fits(100, True, available_mb=64_000.0, pack=13, cores=2)
    check_fleet_fits(80, False, available_mb=64_000.0, pack=10, cores=2)  # real robots: no simulated fleet here


def big_fleet_file(path: Path, n: int) -> Path:
    """``n`` Burgers 2 m apart on a grid, to form the unit grid (the formation's edges from its targets); written
    as JSON, which is YAML, since the YAML writer takes tens of seconds for 10,000 robots."""
    side = int(n**0.5) + 1
    doc = {
        "name": "big",
        "formation": {"name": "grid", "agents": n, "targets": [[float(i % side), float(i // side)] for i in range(n)]},
        "robots": [
            {"name": f"r{i}", "model": "burger", "start": [2.0 * (i % side), 2.0 * (i // side) + 0.5, 0.0]}
            for i in range(n)
        ],
    }
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.slow
def test_fleet_up_with_10000_robots_is_refused_with_the_limit_before_anything_starts(tmp_path: Path) -> None:
    fleet = big_fleet_file(tmp_path / "f10000.yaml", 10_000)
    r = fleet_up_cli(str(fleet), "--out", str(tmp_path / "run"), timeout_s=120.0)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines and all(line.startswith(f"error: {fleet}: formation: ") for line in lines), r.stderr
    assert any("less than or equal to 1000" in line for line in lines)
    assert not (tmp_path / "run" / "logs").exists()


def test_fleet_up_with_1000_robots_is_refused_with_its_needs_before_anything_starts(tmp_path: Path) -> None:
    """Loading the file is linear in the robots' pairs (it was cubic: minutes), then the estimate refuses it: a
    process per robot would not fit in memory, and packed the robots need more cores than any laptop has."""
    fleet = big_fleet_file(tmp_path / "f1000.yaml", 1000)
    line = one_error_line(fleet_up_cli(str(fleet), "--out", str(tmp_path / "run"), "--pack", "1", timeout_s=180.0))
    assert line.startswith("error: 1000 robots need 3002 processes of about 120 MB each, 351.8 GB")
    assert not (tmp_path / "run" / "logs").exists()
    line = one_error_line(fleet_up_cli(str(fleet), "--out", str(tmp_path / "run"), timeout_s=180.0))
    assert line.startswith("error: 1000 robots need at least 35.0 cores")
    assert not (tmp_path / "run" / "logs").exists()
