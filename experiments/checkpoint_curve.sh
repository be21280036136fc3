#!/usr/bin/env bash
# Is a training run's final checkpoint a typical one? Evaluate several of its epochs'
# checkpoints over the same 100 episode seeds (--seed 7) under each rule, and pair each
# with the final one (row - final, 95 % t intervals). Issue 12: grid3x3 P8-E5, where
# pepcrl's final checkpoint fell short of the paper's SR.
#
#   experiments/checkpoint_curve.sh TRAIN_RUN OUT_DIR
#   MAP=grid3x3 SCENARIO=P8-E5 EPOCHS_AT="49 59 69" RULES="point swept" \
#     experiments/checkpoint_curve.sh runs/table3-mvp/grid3x3_P8-E5_pepcrl_swept_s1.train runs/p8e5
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=$1
OUT=$2
MAP=${MAP:-grid3x3}
SCENARIO=${SCENARIO:-P8-E5}
EPOCHS_AT=${EPOCHS_AT:-"49 59 69"}
RULES=${RULES:-"point swept"}
WORKERS=${WORKERS:-2}
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-200}
mkdir -p "$OUT"
# shellcheck source=experiments/record_once.sh
. experiments/record_once.sh
final=$(basename "$(ls -d "$RUN"/checkpoints/epoch_* | sort | tail -1)")
for rule in $RULES; do
  EVAL=(--map "$MAP" --scenario "$SCENARIO" --capture "$rule" --detail agents --max-steps 800
        --episodes 100 --seed 7 --workers "$WORKERS")
  runs=()
  for e in $EPOCHS_AT; do
    ep=epoch_$(printf %05d "$e")
    d="$OUT/${ep}_${rule}"
    record_once "$d" "${EVAL[@]}" --checkpoint "$RUN/checkpoints/$ep"
    runs+=("$d")
  done
  d="$OUT/${final}_${rule}"
  record_once "$d" "${EVAL[@]}" --checkpoint "$RUN/checkpoints/$final"
  echo "## $MAP $SCENARIO, $rule capture: epochs $EPOCHS_AT against the final one ($final)"
  $T report "${runs[@]}" "$d" --paired "$(basename "$d")" --no-cache
done
