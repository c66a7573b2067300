#!/usr/bin/env bash
# A robot's install: `pip install .` (no extras) into a fresh venv gives the agent, bridge, router and doctor without
# numba or matplotlib, and simfleet's commands answer with one line naming the extra and exit code 2.
set -euo pipefail
cd "$(dirname "$0")/.."
unset PYTHONPATH  # the installed package is under test, not this tree
PY=${PYTHON:-python3}
started=$SECONDS
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# Built from a copy, so this tree gets no build/ or *.egg-info.
mkdir "$work/src"
tar -c --exclude=__pycache__ pyproject.toml README.md agent bridge simfleet triform | tar -x -C "$work/src"
# The venv gets no pip of its own (ensurepip is most of a venv's creation time): this pip installs into it, and
# byte-compiling is left to the first import.
"$PY" -m venv --without-pip "$work/venv"
"$PY" -m pip --python "$work/venv/bin/python" install -qq --no-compile "$work/src"
installed=$SECONDS
bin=$work/venv/bin

fail() {
  echo "robot install check: $*" >&2
  exit 1
}

for mod in numba matplotlib; do
  if "$bin/python" -c "import $mod" 2>/dev/null; then
    fail "'pip install .' brought $mod, which only the sim extra may"
  fi
done

for cmd in "agent --help" "bridge --help" "router --help" "doctor --help" "deploy render --help" \
  "formation check configs/formations/square.yaml"; do
  # shellcheck disable=SC2086  # the words of $cmd are the arguments
  "$bin/triform" $cmd >"$work/out" 2>&1 || { cat "$work/out" >&2; fail "'triform $cmd' failed"; }
done

help=$("$bin/triform" --help)
for cmd in sim fleet experiment; do
  grep -Eq "[│ ]$cmd " <<<"$help" || fail "'triform --help' does not list $cmd"
done

expect_refusal() {
  local where=$1
  shift
  local rc=0
  "$bin/triform" "$@" >"$work/out" 2>"$work/err" || rc=$?
  local want="error: '$where' needs the simulation extra: pip install 'triform[sim]'"
  [ "$rc" = 2 ] || { cat "$work/err" >&2; fail "'triform $*' exited $rc, not 2"; }
  [ "$(cat "$work/err")" = "$want" ] || { cat "$work/err" >&2; fail "'triform $*' did not say: $want"; }
  [ ! -s "$work/out" ] || fail "'triform $*' wrote to stdout"
}
expect_refusal "triform sim" sim x
expect_refusal "triform formation show" formation show configs/formations/square.yaml

echo "robot install check: ok in $((SECONDS - started)) s (install $((installed - started)) s, commands $((SECONDS - installed)) s):" \
  "pip install . without extras, no numba, no matplotlib"
