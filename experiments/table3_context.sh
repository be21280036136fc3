#!/usr/bin/env bash
# Issue 12, must-show 2: what the Table III sweep's trained cells are compared with. For
# each of the nine cells, random, greedy and pepcrl's untrained checkpoint (its epoch 0,
# saved before G first fills) are evaluated over the sweep's 100 episode seeds (--seed 7)
# under each rule, and every trained cell (pepcrl, a-mvp, b-mvp) is paired against random,
# the untrained checkpoint and a-mvp (row - reference, 95 % t intervals).
#
#   experiments/table3_context.sh [SWEEP_DIR] [OUT_DIR]
#   RULES=point HEURISTICS= MAPS=grid3x3 experiments/table3_context.sh runs/table3-mvp runs/t3ctx
set -euo pipefail
cd "$(dirname "$0")/.."
SWEEP=${1:-runs/table3-mvp}
OUT=${2:-runs/table3-context}
RULES=${RULES:-"point swept"}
MAPS=${MAPS:-"grid3x3 grid4x5 city"}
SCENARIOS=${SCENARIOS:-"P6-E3 P7-E4 P8-E5"}
WORKERS=${WORKERS:-2}
HEURISTICS=${HEURISTICS-greedy}   # beside random, which is always evaluated (the reference)
NAMES=$(echo random $HEURISTICS | tr ' ' '\n' | awk 'NF && !seen[$0]++')
EPISODES=${EPISODES:-100}   # fewer only for a smoke run: the claims need 100
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-200}   # the paired tables on one line each in a log
mkdir -p "$OUT"
# shellcheck source=experiments/record_once.sh
. experiments/record_once.sh
for map in $MAPS; do
  for sc in $SCENARIOS; do
    for rule in $RULES; do
      cell="${map}_${sc}"
      EVAL=(--map "$map" --scenario "$sc" --capture "$rule" --detail agents --max-steps 800
            --episodes "$EPISODES" --seed 7 --workers "$WORKERS")
      for name in $NAMES; do
        record_once "$OUT/${cell}_${name}_${rule}" "${EVAL[@]}" --algo "$name"
      done
      record_once "$OUT/${cell}_pepcrl-untrained_${rule}" "${EVAL[@]}" \
          --checkpoint "$SWEEP/${cell}_pepcrl_swept_s1.train/checkpoints/epoch_00000"
      # the sweep's evaluations: <cell>.eval is the training rule (swept), .eval-point the other
      suffix=$([ "$rule" = swept ] && echo eval || echo "eval-$rule")
      trained=()
      for algo in pepcrl a-mvp b-mvp; do
        e="$SWEEP/${cell}_${algo}_swept_s1.$suffix"
        [ -d "$e" ] && trained+=("$e")
      done
      # and pepcrl against a-mvp (the same learner with uniform sampling: the PN's effect)
      pair=("${cell}_random_${rule}" "${cell}_pepcrl-untrained_${rule}")
      [ -d "$SWEEP/${cell}_a-mvp_swept_s1.$suffix" ] && pair+=("${cell}_a-mvp_swept_s1.$suffix")
      refs=("$OUT/${cell}_pepcrl-untrained_${rule}")
      for name in $NAMES; do refs+=("$OUT/${cell}_${name}_${rule}"); done
      for ref in "${pair[@]}"; do
        echo "## $map $sc, $rule capture: paired against $ref"
        $T report "${trained[@]}" "${refs[@]}" --paired "$ref" --no-cache
      done
    done
  done
done
