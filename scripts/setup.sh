#!/usr/bin/env bash
# Create .venv (if missing) and install triform with its test, DDS, Foxglove and simulation extras (a robot's install is
# `pip install triform`, plus [dds] for the plain-DDS backend).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e '.[dev,dds,foxglove,sim,cluster]'
