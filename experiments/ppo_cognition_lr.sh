#!/usr/bin/env bash
# PPO's fall in the session-15 sweep (grid3x3 P7-E4: SR 0.63 -> 0.30; the only change
# for PPO was F's learning rate, 1e-4 -> 1e-3): is it that lr, or one training seed?
# Trains PPO at both lrs with another seed (2), in parallel, at the sweep's budget, and
# evaluates each over the same 100 point-capture episodes (--seed 7), paired against
# each other, the sweep's seed-1 runs at both lrs and its random.
#
#   experiments/ppo_cognition_lr.sh OLD_SWEEP NEW_SWEEP OUT [SCENARIO [SEED]]
#   experiments/ppo_cognition_lr.sh runs/table3 runs/table3-s15 runs/ppo-lr P7-E4 2
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=$1
NEW=$2
OUT=$3
SCENARIO=${4:-P7-E4}
SEED=${5:-2}
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-200}
mkdir -p "$OUT"
tag=$(echo "$SCENARIO" | tr 'A-Z' 'a-z' | tr -d -)
for lr in 1e-3 1e-4; do
  experiments/cell_run.sh "$OUT/$tag-s$SEED-lr$lr" ppo "$SCENARIO" "$SEED" \
    --set cognition.lr=$lr &
done
wait
cell=grid3x3_${SCENARIO}_ppo_swept_s1
echo "## grid3x3 $SCENARIO PPO, point capture, paired against seed $SEED at lr 1e-3"
$T report "$OUT/$tag-s$SEED-lr1e-3.eval-point" "$OUT/$tag-s$SEED-lr1e-4.eval-point" \
  "$NEW/$cell.eval-point" "$OLD/$cell.eval-point" \
  "$OLD/grid3x3_${SCENARIO}_random_swept_s1.eval-point" \
  --paired "$tag-s$SEED-lr1e-3.eval-point" --no-cache
