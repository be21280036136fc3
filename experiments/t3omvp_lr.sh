#!/usr/bin/env bash
# T3OMVP's greedy policies in the session-15 sweep are state-blind: grid3x3 P6-E3 and
# P7-E4 always go straight, their Q-values' sd over frames 0.0001 and 0.003 (against 30
# for DQN), while F's features still move (experiments/action_shares.py). The spread of
# its test episodes' Q-values falls from 3.3 at epoch 8 to 0.0004 at epoch 72: its own
# network goes blind, not F. Does a smaller step (dqn.lr, T3OMVP's default 1e-3) keep it
# seeing? Trains T3OMVP at LR with the sweep's budget and seed on the given scenarios
# (in parallel), evaluates each over the sweep's 100 point-capture episodes (--seed 7),
# and compares, paired, with the sweep's cell and random; then the turns each takes.
#
#   experiments/t3omvp_lr.sh SWEEP OUT [LR [SEED [SCENARIO ...]]]
#   experiments/t3omvp_lr.sh runs/table3-s15 runs/t3-lr 1e-4 1 P6-E3 P7-E4
set -euo pipefail
cd "$(dirname "$0")/.."
SWEEP=$1
OUT=$2
LR=${3:-1e-4}
SEED=${4:-1}
shift $(( $# < 4 ? $# : 4 ))
SCENARIOS=("${@:-P6-E3}")
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-200}
mkdir -p "$OUT"
one() {
  experiments/cell_run.sh "$OUT/$(echo "$1" | tr 'A-Z' 'a-z' | tr -d -)-s$SEED-lr$LR" t3omvp "$1" \
    "$SEED" --set dqn.lr="$LR"
}
for sc in "${SCENARIOS[@]}"; do one "$sc" & done
wait
for sc in "${SCENARIOS[@]}"; do
  run=$OUT/$(echo "$sc" | tr 'A-Z' 'a-z' | tr -d -)-s$SEED-lr$LR
  cell=$SWEEP/grid3x3_${sc}_t3omvp_swept_s1
  echo "## grid3x3 $sc T3OMVP, point capture: dqn.lr $LR (seed $SEED) against the sweep's 1e-3"
  $T report "$run.eval-point" "$cell.eval-point" "$SWEEP/grid3x3_${sc}_random_swept_s1.eval-point" \
    --paired "$(basename "$cell").eval-point" --no-cache
  .venv/bin/python experiments/action_shares.py "$run.eval-point" "$cell.eval-point" --episodes 100
done
