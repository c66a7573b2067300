#!/usr/bin/env bash
# Every experiment behind docs/experiments.md; results land in docs/experiments/*.json, figures in docs/figures/.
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

keep() {  # keep FOLDER NAME: results (and replays) as docs/experiments/NAME*.json, figures in docs/figures/NAME/
  local src=$1 name=$2
  mkdir -p "$DOCS" "docs/figures/$name"
  cp "$src"/results.json "$DOCS/$name.json"
  [ -f "$src"/replay.json ] && cp "$src"/replay.json "$DOCS/$name-replay.json"
  cp "$src"/*.png "docs/figures/$name/" 2>/dev/null || true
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
$T experiment montecarlo rectangle --trials $((TRIALS / 5)) --method proposed --duration 120 \
  --out "$RUNS/montecarlo-rectangle-120s"
keep "$RUNS/montecarlo-rectangle-120s" montecarlo-rectangle-120s
for f in hexagon rectangle square two-triangles; do
  $T experiment sweep "$f" --loss 0,0.1,0.2,0.4,0.6 --latency 0,0.05,0.1,0.2,0.4 --trials "$SWEEP_TRIALS" \
    --out "$RUNS/sweep-$f"
  keep "$RUNS/sweep-$f" "sweep-$f"
done
$T experiment large --sizes 10,25,50,100 --shapes grid,disk,letter --trials "$LARGE_TRIALS" --duration 120 \
  --out "$RUNS/large"
keep "$RUNS/large" large
if $T fleet --help >/dev/null 2>&1; then
  $T experiment crosscheck exp1-square-line --points 0:0,0.2:0.05,0.4:0.1,0.2:0.2 --seeds 20 \
    --out "$RUNS/crosscheck-exp1-square-line"
  keep "$RUNS/crosscheck-exp1-square-line" crosscheck-exp1-square-line
fi
.venv/bin/python bench/batch_vs_sim.py --out "$DOCS/batch-vs-sim.json"
.venv/bin/python bench/bench_law.py --out "$DOCS/bench-law.json"
.venv/bin/python bench/bench_batch.py --out "$DOCS/bench-batch.json"
