#!/usr/bin/env bash
# Set up, then lint, type-check and run the default test suite on two workers (TEST_WORKERS; most tests wait
# on real processes and the network more than they compute). Slow soaks: .venv/bin/pytest -m slow.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
.venv/bin/mypy agent bridge simfleet triform
.venv/bin/pytest -n "${TEST_WORKERS:-2}" "$@"
