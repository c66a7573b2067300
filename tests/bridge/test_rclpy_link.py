"""The rclpy backend where rclpy is not installed (triform's own environment): one error line saying how to get it.

The backend itself, against rclpy TurtleBot3 nodes, is tested in ``tests/simfleet/standins/test_rclpy_interop.py``.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.errors import LinkError
from bridge.link import LinkSettings, open_link
from bridge.rclpy_link import INSTALL_HINT

pytestmark = pytest.mark.skipif(importlib.util.find_spec("rclpy") is not None, reason="rclpy is installed here")
REPO = Path(__file__).resolve().parents[2]


def test_without_rclpy_the_link_says_how_to_get_it() -> None:
    with pytest.raises(LinkError) as err:
        open_link("rclpy", LinkSettings(robot="tb3_0", v_max=0.26, w_max=1.82))
    assert str(err.value) == INSTALL_HINT
    assert "source /opt/ros/<distro>/setup.bash" in INSTALL_HINT and "pip install" in INSTALL_HINT


@pytest.mark.multiprocess
def test_fleet_up_with_rclpy_robots_and_no_rclpy_is_one_error_line(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "triform", "fleet", "up", "exp1-square-line", "--robots", "rclpy", "--no-progress",
         "--out", str(tmp_path / "run")],
        cwd=REPO, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith(f"error: {sys.executable} cannot run an rclpy bridge"), lines
    assert INSTALL_HINT in lines[0] and "Traceback" not in done.stderr
    assert not (tmp_path / "run" / "logs").exists()  # nothing was started
