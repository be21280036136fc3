#!/usr/bin/env bash
# Issue 12, must-show 1: train pepcrl on grid3x3 P6-E3 with the README's training command
# for each seed, evaluate the final checkpoint, the untrained one (epoch 0, saved before
# G first fills), random and greedy on the same 100 episode seeds (--seed 7), and print
# Table III and the paired differences.
#
#   experiments/learning.sh [OUT_DIR]          (defaults below; override with env vars)
#   ALGO=b-mvp SEEDS="1 2 3" EPOCHS=80 experiments/learning.sh runs/learning
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/learning}
ALGO=${ALGO:-pepcrl}
SEEDS=${SEEDS:-"1 2 3"}
EPOCHS=${EPOCHS:-80}
WORKERS=${WORKERS:-2}
EVAL_EPISODES=${EVAL_EPISODES:-100}
MAP=${MAP:-grid3x3}
SCENARIO=${SCENARIO:-P6-E3}
CAPTURE=${CAPTURE:-swept}
EXTRA=${EXTRA:-}   # e.g. EXTRA="--set dqn.lr=1e-3"
T=.venv/bin/pepcrl-tools
mkdir -p "$OUT"
EVAL=(--map "$MAP" --scenario "$SCENARIO" --capture "$CAPTURE" --episodes "$EVAL_EPISODES"
      --workers "$WORKERS" --seed 7 --detail agents)
for name in random greedy; do
  [ -d "$OUT/eval-$name" ] || $T record "${EVAL[@]}" --algo "$name" --out "$OUT/eval-$name"
done
for s in $SEEDS; do
  run="$OUT/$ALGO-s$s"
  # a run killed before its last epoch is set aside and trained again (an evaluation of
  # a partial run would read its last checkpoint as the final one)
  if [ -d "$run" ] && [ ! -d "$run/checkpoints/epoch_$(printf %05d $((EPOCHS - 1)))" ]; then
    mv "$run" "$run.partial-$(date +%s)"
  fi
  if [ ! -d "$run" ]; then
    # shellcheck disable=SC2086
    /usr/bin/time -f "train $ALGO seed $s: %e s wall" \
      $T record --map "$MAP" --scenario "$SCENARIO" --capture "$CAPTURE" --algo "$ALGO" \
        --epochs "$EPOCHS" --seed "$s" --workers "$WORKERS" --detail agents $EXTRA --out "$run"
  fi
  [ -d "$OUT/eval-$ALGO-s$s" ] || $T record "${EVAL[@]}" --checkpoint "$run" --out "$OUT/eval-$ALGO-s$s"
  [ -d "$OUT/eval-$ALGO-s$s-untrained" ] || $T record "${EVAL[@]}" \
      --checkpoint "$run/checkpoints/epoch_00000" --out "$OUT/eval-$ALGO-s$s-untrained"
done
$T report "$OUT"/eval-* --paper --format md --no-cache
for s in $SEEDS; do  # differences are (row - reference): trained minus untrained / random
  for ref in "eval-$ALGO-s$s-untrained" eval-random; do
    $T report "$OUT/eval-$ALGO-s$s" "$OUT/eval-$ALGO-s$s-untrained" "$OUT/eval-random" \
        "$OUT/eval-greedy" --paired "$ref" --no-cache
  done
done
$T report "$OUT/$ALGO"-s* --learning 10 --no-cache
