#!/usr/bin/env bash
# Set up, then run the main demo: the paper's Experiment 1 as a distributed fleet (one agent and one bridge
# process per simulated TurtleBot3, a Zenoh router, a network emulator), or, until the fleet runtime is
# installed, the same scenario in one process.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if .venv/bin/triform fleet --help >/dev/null 2>&1; then
  exec .venv/bin/triform fleet up exp1-square-line --out runs/demo "$@"
fi
exec .venv/bin/triform sim exp1-square-line --out runs/demo "$@"
