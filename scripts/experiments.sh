#!/usr/bin/env bash
# Every experiment behind docs/experiments.md, then its figures, results and reports copied to docs/experiments/.
# Runs resume: interrupt at will and run again. RUNS (default runs/experiments) holds the full trial records.
# Sizes: TRIALS (Monte-Carlo, default 10000), SWEEP_TRIALS (per grid cell, default 200), LARGE_TRIALS (20).
set -euo pipefail
cd "$(dirname "$0")/.."
T=.venv/bin/triform
RUNS=${RUNS:-runs/experiments}
DOCS=docs/experiments
TRIALS=${TRIALS:-10000}
SWEEP_TRIALS=${SWEEP_TRIALS:-200}
LARGE_TRIALS=${LARGE_TRIALS:-20}
mkdir -p "$DOCS"

keep() {  # keep FOLDER NAME: the small outputs of an experiment folder, under docs/experiments/NAME
  local src=$1 dst=$DOCS/$2
  mkdir -p "$dst"
  cp "$src"/results.json "$src"/report.md "$dst"/
  cp "$src"/*.png "$dst"/
  [ -f "$src"/replay.json ] && cp "$src"/replay.json "$dst"/ || true
}

for f in hexagon rectangle square two-triangles; do
  $T experiment montecarlo "$f" --trials "$TRIALS" --start random,line --out "$RUNS/montecarlo-$f"
  $T experiment replay "$RUNS/montecarlo-$f" --limit 5 --timeout 30
  keep "$RUNS/montecarlo-$f" "montecarlo-$f"
done
for f in square two-triangles; do
  $T experiment montecarlo "$f" --trials $((TRIALS / 5)) --start random,line --robot unicycle --v-max 0.2 --duration 60 \
    --w-max 0.9 --out "$RUNS/montecarlo-$f-unicycle"
  keep "$RUNS/montecarlo-$f-unicycle" "montecarlo-$f-unicycle"
done
$T experiment montecarlo hexagon --trials $((TRIALS / 5)) --start random,line --order 2 --out "$RUNS/montecarlo-hexagon-heun"
keep "$RUNS/montecarlo-hexagon-heun" montecarlo-hexagon-heun
for f in hexagon rectangle square two-triangles; do
  $T experiment sweep "$f" --loss 0,0.1,0.2,0.4,0.6 --latency 0,0.05,0.1,0.2,0.4 --trials "$SWEEP_TRIALS" \
    --out "$RUNS/sweep-$f"
  keep "$RUNS/sweep-$f" "sweep-$f"
done
$T experiment large --sizes 10,25,50,100 --shapes grid,disk,letter --trials "$LARGE_TRIALS" --duration 60 \
  --out "$RUNS/large"
keep "$RUNS/large" large
if $T fleet --help >/dev/null 2>&1; then
  $T experiment crosscheck exp1-square-line --points 0:0,0.2:0.05,0.4:0.1,0.2:0.2 --seeds 20 \
    --out "$RUNS/crosscheck-exp1-square-line"
  mkdir -p "$DOCS/crosscheck-exp1-square-line"
  cp "$RUNS"/crosscheck-exp1-square-line/{results.json,report.md} "$DOCS/crosscheck-exp1-square-line/"
fi
.venv/bin/python bench/bench_law.py --out "$DOCS/bench-law.json"
.venv/bin/python bench/bench_batch.py --out "$DOCS/bench-batch.json"
