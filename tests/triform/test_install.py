"""A robot's install has no simulation extra: its commands work without numba and matplotlib, simfleet's refuse in
one line. Here those modules are made unimportable in the child (``sys.modules[name] = None``); the fresh venv with
``pip install .`` is ``scripts/robot-install-check.sh``, run by CI."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from simfleet.cli import SIM_EXTRA_MODULES

ROOT = Path(__file__).resolve().parents[2]
SQUARE = str(ROOT / "configs" / "formations" / "square.yaml")


def without_sim_extra(*args: str) -> subprocess.CompletedProcess[str]:
    """``triform ARGS`` in a child that cannot import the sim extra's modules."""
    script = (
        "import sys\n"
        f"for name in {SIM_EXTRA_MODULES!r}:\n"
        "    sys.modules[name] = None\n"
        f"sys.argv = ['triform', *{list(args)!r}]\n"
        "from triform.cli import main\n"
        "main()\n"
    )
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=ROOT)


def imported_modules(package: str) -> dict[str, set[str]]:
    """Every absolute import in each module of ``package``, function bodies included."""
    out: dict[str, set[str]] = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        names: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module)
        out[str(path.relative_to(ROOT))] = names
    return out


def test_the_sim_extra_is_what_simfleet_checks_for() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    name = re.compile(r"[A-Za-z0-9_.-]+")
    sim = {m.group() for req in project["optional-dependencies"]["sim"] if (m := name.match(req))}
    core = {m.group() for req in project["dependencies"] if (m := name.match(req))}
    assert sim == set(SIM_EXTRA_MODULES) and not sim & core


@pytest.mark.parametrize(
    ("package", "forbidden"),
    [("agent", {"bridge", "simfleet"}), ("bridge", {"simfleet"}), ("triform", set())],
)
def test_the_robot_packages_import_no_simulation_module(package: str, forbidden: set[str]) -> None:
    forbidden |= {*SIM_EXTRA_MODULES, "mpl_toolkits"}
    bad = {
        module: sorted(n for n in names if n.split(".")[0] in forbidden)
        for module, names in imported_modules(package).items()
    }
    assert {k: v for k, v in bad.items() if v} == {}


@pytest.mark.parametrize(
    "args",
    [
        ["agent", "--help"],
        ["bridge", "--help"],
        ["router", "--help"],
        ["doctor", "--help"],
        ["deploy", "render", "--help"],
        ["formation", "check", SQUARE],
    ],
)
def test_the_robot_commands_run_without_the_sim_extra(args: list[str]) -> None:
    r = without_sim_extra(*args)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and r.stdout


@pytest.mark.parametrize(
    ("args", "where"),
    [
        (["sim", "no-such-scenario"], "triform sim"),
        (["formation", "show", SQUARE], "triform formation show"),
        (["fleet", "up", "exp1-square-line"], "triform fleet up"),
        (["experiment", "report", "no-such-folder"], "triform experiment report"),
    ],
)
def test_simfleet_commands_name_the_extra_in_one_line_and_exit_2(args: list[str], where: str) -> None:
    r = without_sim_extra(*args)
    assert (r.returncode, r.stdout) == (2, "")
    assert r.stderr.splitlines() == [f"error: '{where}' needs the simulation extra: pip install 'triform[sim]'"]


def test_simfleet_commands_are_still_listed_and_explain_themselves() -> None:
    listing = without_sim_extra("--help")
    assert listing.returncode == 0
    for name in ("sim", "reproduce", "fleet", "experiment", "simfleet"):
        assert re.search(rf"\b{name}\b", listing.stdout), name
    usage = without_sim_extra("fleet", "up", "--help")
    assert usage.returncode == 0 and "SCENARIO" in usage.stdout.upper()
