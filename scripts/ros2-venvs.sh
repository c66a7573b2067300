#!/usr/bin/env bash
# Create the two ROS 2 client venvs the interop tests run their rclpy nodes in; idempotent, and a rerun that finds
# both complete only compares two stamp files. Jazzy wheels carry Fast DDS 2.14, Kilted wheels Fast DDS 3.2; both
# install the distribution ros-rclpy, hence one venv each, under ${TRIFORM_ROS2_HOME:-$HOME/.cache/triform/ros2}/
# {jazzy,kilted} (outside the clone; tests/simfleet/standins/test_rclpy_interop.py looks there too). pydantic is
# there because the stand-in shares its robot model with simfleet (simfleet/standins/rclpy_tb3.py). triform's own
# runtime dependencies (pyproject's, not the extras) go in too, so that `<venv>/bin/python -m triform bridge` with
# PYTHONPATH at the clone is an rclpy bridge (the rclpy backend); their own stamp holds that list.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${TRIFORM_ROS2_HOME:-$HOME/.cache/triform/ros2}
PY=${PYTHON:-python3}

declare -A SPECS=(
  [jazzy]="ros-jazzy-rclpy[fastrtps]==7.1.6 ros-jazzy-geometry-msgs ros-jazzy-nav-msgs pydantic>=2.6"
  [kilted]="ros-rclpy[fastrtps]==9.1.2 ros-geometry-msgs ros-nav-msgs pydantic>=2.6"
)

for distro in jazzy kilted; do
  venv="$ROOT/$distro"
  stamp="$venv/.triform-ready"
  # The stamp holds the requirement line: an unchanged line is a no-op, a changed one installs into the same venv.
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "${SPECS[$distro]}" ]; then
    continue
  fi
  [ -x "$venv/bin/python" ] || { mkdir -p "$ROOT" && "$PY" -m venv "$venv"; }
  # shellcheck disable=SC2086  # the spec is a list of requirements
  "$venv/bin/python" -m pip install --quiet ${SPECS[$distro]} 2> >(grep -v "is ignored: it is neither" >&2)
  "$venv/bin/python" -c 'import rclpy, geometry_msgs.msg, nav_msgs.msg, pydantic'
  printf '%s' "${SPECS[$distro]}" > "$stamp"
  echo "ros2-venvs: $venv ready" >&2
done

for distro in jazzy kilted; do
  venv="$ROOT/$distro"
  stamp="$venv/.triform-runtime"
  deps=$("$venv/bin/python" -c 'import tomllib; print(" ".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["dependencies"]))')
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$deps" ]; then
    continue
  fi
  # shellcheck disable=SC2086
  "$venv/bin/python" -m pip install --quiet $deps 2> >(grep -v "is ignored: it is neither" >&2)
  PYTHONPATH=$PWD "$venv/bin/python" -c 'import rclpy, triform.cli, bridge.rclpy_link'
  printf '%s' "$deps" > "$stamp"
  echo "ros2-venvs: $venv runs the rclpy bridge" >&2
done
