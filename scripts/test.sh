#!/usr/bin/env bash
# Set up, then lint, type-check and run the default test suite (slow soaks: .venv/bin/pytest -m slow).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
.venv/bin/mypy agent bridge simfleet triform
.venv/bin/pytest "$@"
