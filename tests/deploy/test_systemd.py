"""The systemd units pass ``systemd-analyze verify`` (templates instantiated for a robot)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

UNITS = Path(__file__).resolve().parents[2] / "deploy" / "systemd"

pytestmark = pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="needs systemd-analyze")


def verify(paths: list[Path]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["systemd-analyze", "verify", "--man=no", *map(str, paths)], capture_output=True, text=True, timeout=60
    )


def test_units_verify(tmp_path: Path) -> None:
    paths = []
    for unit in sorted(UNITS.glob("*.service")):
        name = unit.name.replace("@.service", "@tb3_0.service")
        shutil.copy(unit, tmp_path / name)
        paths.append(tmp_path / name)
    assert {p.name for p in paths} == {
        "triform-router.service",
        "triform-site-router.service",
        "triform-bridge@tb3_0.service",
        "triform-agent@tb3_0.service",
        "triform-robot@tb3_0.service",
        "triform-guard@tb3_0.service",
        "triform-ros2dds.service",
    }
    out = verify(paths)
    assert out.returncode == 0 and out.stderr.strip() == "", out.stderr


def test_the_verifier_does_reject_a_broken_unit(tmp_path: Path) -> None:
    bad = tmp_path / "broken.service"
    bad.write_text("[Service]\nExecStart=relative/triform router\n")
    assert verify([bad]).returncode != 0
