#!/usr/bin/env bash
# Set up, then lint, type-check and run the default test suite on two workers (TEST_WORKERS): the tests that run
# real processes against the wall clock on one of them in turn (tests/conftest.py), the rest beside them.
# Slow soaks: .venv/bin/pytest -m slow.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
.venv/bin/mypy agent bridge simfleet triform
.venv/bin/pytest -n "${TEST_WORKERS:-2}" --dist loadgroup "$@"
