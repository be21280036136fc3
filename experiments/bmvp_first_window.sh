#!/usr/bin/env bash
# Issue 12, line 3: the one Table III run whose test curve did not rise from its first 10
# epochs to its last 10 (b-mvp, grid3x3 P6-E3, seed 1). Did it learn inside the first
# window? Trains the sweep's own cell again (deterministic: its checkpoints must match the
# Table III sweep's), prints its first and last 10 epochs, then evaluates the checkpoints
# of epoch 4 (the last one before Algorithm 1 first runs: G holds 60 entries at epoch 5)
# and epoch 9 (the end of the first window) over the same 100 episodes (--seed 7) as the
# final one, each paired with it (row - final, 95 % t intervals).
#
#   experiments/bmvp_first_window.sh [OUT_ROOT]    # default runs/; about 12 min of one core
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=${1:-runs}
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-200}
$T sweep experiments/table3.toml --out "$ROOT/bmvp-s1-probe" --workers 1 \
  --set 'grid.maps=["grid3x3"]' --set 'grid.scenarios=["P6-E3"]' --set 'grid.algorithms=["b-mvp"]'
$T report "$ROOT/bmvp-s1-probe" --learning 10 --no-cache
MAP=grid3x3 SCENARIO=P6-E3 EPOCHS_AT="4 9" RULES="swept" WORKERS=1 \
  experiments/checkpoint_curve.sh "$ROOT/bmvp-s1-probe/grid3x3_P6-E3_b-mvp_swept_s1.train" \
  "$ROOT/bmvp-s1-curve"
