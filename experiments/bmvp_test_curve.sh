#!/usr/bin/env bash
# Issue 12, line 3: b-mvp's grid3x3 P6-E3 Table III curve, with 10 test episodes per
# epoch in place of the spec's 1. Test episodes are greedy, have seeds of their own
# ((seed, "eval", epoch, i)) and never enter G, so the training run must be the same:
# this checks every tensor of every epoch's checkpoint against the Table III sweep's
# cell (the files' metadata holds the spec, so their bytes differ), then prints the first and last 10 epochs (100 test episodes per window) and
# draws the curves. Point capture only for the final evaluation (as the sweep's line 5).
#
#   experiments/bmvp_test_curve.sh [SWEEP_DIR] [OUT_ROOT]   # default runs/table3-s15 runs/
#   (about 20 min of one core)
set -euo pipefail
cd "$(dirname "$0")/.."
REF=${1:-runs/table3-s15}
ROOT=${2:-runs}
OUT="$ROOT/bmvp-tests10"
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-200}
CELL=grid3x3_P6-E3_b-mvp_swept_s1
$T sweep experiments/table3.toml --out "$OUT" --workers 1 \
  --set 'grid.maps=["grid3x3"]' --set 'grid.scenarios=["P6-E3"]' --set 'grid.algorithms=["b-mvp"]' \
  --set 'eval.capture=["point"]' --set 'train.test_episodes=10'
.venv/bin/python experiments/checkpoint_tensors_same.py "$REF/$CELL.train" "$OUT/$CELL.train"
.venv/bin/python experiments/sweep_same.py "$REF" "$OUT" || true
$T report "$OUT/$CELL.train" --learning 10 --no-cache
$T report "$REF/$CELL.train" --learning 10 --no-cache
$T report "$OUT/$CELL.train" --plots "$ROOT/bmvp-tests10-plots" --kind test --no-cache
