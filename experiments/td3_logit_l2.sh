#!/usr/bin/env bash
# TD3-DMAP's greedy policy froze on one turn in the session-15 sweep (grid3x3 P8-E5:
# always right, SR 0.00; its actor's entropy 0 from epoch 12 on): the softmax of its
# deterministic actor saturated. Does a logit L2 term (algo.logit_l2, as MADDPG's
# 1e-3) keep it alive? Trains TD3-DMAP with it at the sweep's budget and seed on each
# grid3x3 scenario (two at a time), evaluates each over the sweep's 100 point-capture
# episodes (--seed 7), and compares, paired, with the sweep's cell (logit_l2 0) and
# random; then the turns each policy takes (experiments/action_shares.py).
#
#   experiments/td3_logit_l2.sh SWEEP OUT [L2 [SEED]]
#   experiments/td3_logit_l2.sh runs/table3-s15 runs/td3-l2 1e-3 1
set -euo pipefail
cd "$(dirname "$0")/.."
SWEEP=$1
OUT=$2
L2=${3:-1e-3}
SEED=${4:-1}
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-200}
mkdir -p "$OUT"
one() {
  experiments/cell_run.sh "$OUT/$(echo "$1" | tr 'A-Z' 'a-z' | tr -d -)-s$SEED-l2$L2" td3-dmap "$1" \
    "$SEED" --set algo.logit_l2="$L2"
}
one P8-E5 & one P6-E3 & wait
one P7-E4
for sc in P6-E3 P7-E4 P8-E5; do
  run=$OUT/$(echo "$sc" | tr 'A-Z' 'a-z' | tr -d -)-s$SEED-l2$L2
  cell=$SWEEP/grid3x3_${sc}_td3-dmap_swept_s1
  echo "## grid3x3 $sc TD3-DMAP, point capture: logit_l2 $L2 (seed $SEED) against the sweep's 0"
  $T report "$run.eval-point" "$cell.eval-point" "$SWEEP/grid3x3_${sc}_random_swept_s1.eval-point" \
    --paired "$(basename "$cell").eval-point" --no-cache
  .venv/bin/python experiments/action_shares.py "$run.eval-point" "$cell.eval-point" --episodes 100
done
