"""What the rclpy interop tests share, importable by triform's Python and by a ROS 2 venv's (no pytest here): where
the venvs of ``scripts/ros2-venvs.sh`` are, the loopback-only network namespace, and the rclpy stand-in process."""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import asdict
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[3]
STANDIN = REPO / "simfleet" / "standins" / "rclpy_tb3.py"
ROS2_HOME = Path(os.environ.get("TRIFORM_ROS2_HOME", Path.home() / ".cache" / "triform" / "ros2"))
LOOPBACK_NETNS = [
    "unshare", "--net", "--pid", "--fork", "--kill-child", "--mount-proc", "bash", "-c",
    'ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec "$@"', "_",
]  # fmt: skip
SCENARIO_TIMEOUT_S = 240.0


def ros2_python(distro: str, bridge: bool = False) -> Path | None:
    """The Python of the ``distro`` venv made by ``scripts/ros2-venvs.sh``, or ``None`` when it is not there
    (``bridge``: nor triform's runtime dependencies in it, which the rclpy backend needs)."""
    venv = ROS2_HOME / distro
    python = venv / "bin" / "python"
    stamps = [".triform-ready", *([".triform-runtime"] if bridge else [])]
    return python if python.is_file() and all((venv / s).is_file() for s in stamps) else None


class RosProcess:
    """``rclpy_tb3.py ROLE`` in a ROS 2 venv: started, ready (its nodes exist), stopped by SIGTERM, its report."""

    def __init__(self, python: Path, role: str, specs: list[Any], report: Path, log: Path) -> None:
        self.report_path = report
        self._log = log.open("wb")
        payload = json.dumps([asdict(s) for s in specs], default=lambda o: o.model_dump())  # DriftSpec
        self.proc = subprocess.Popen(
            [str(python), str(STANDIN), role, payload, "--report", str(report)],
            stdout=subprocess.PIPE, stderr=self._log,
        )  # fmt: skip
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if line.strip() != b"ready":
            self.proc.kill()
            raise RuntimeError(f"{role} did not start: {line!r}; see {log}")

    def stop(self) -> dict[str, Any]:
        self.proc.terminate()
        self.proc.wait(timeout=20)
        self._log.close()
        result: dict[str, Any] = json.loads(self.report_path.read_text())
        return result


def run_in_namespace(python: str, module: str, *args: str, out: Path) -> dict[str, Any]:
    """``python -m module ARGS OUT`` in a loopback-only network namespace; the ``OUT/result.json`` it wrote."""
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    cmd = [*LOOPBACK_NETNS, python, "-m", module, *args, str(out)]
    done = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, timeout=SCENARIO_TIMEOUT_S, check=False)
    assert done.returncode == 0, f"scenario failed ({done.returncode}): {done.stderr.decode()[-3000:]}"
    result: dict[str, Any] = json.loads((out / "result.json").read_text())
    return result
