#!/usr/bin/env bash
# A baseline at the shared replay defaults of session 14 (G of 240 entries, Algorithm 1
# from 60, F at lr 1e-3; DQN also at the family's α 1e-3 and τ 0.01) against the same
# cell of a Table III sweep trained before them (G = the last epoch's 2N entries, F at
# 1e-4; DQN at Table II's α 1e-4, τ 0.001), paired over the same 100 point-capture
# evaluation episodes (--seed 7), beside the new run's untrained checkpoint (epoch 0)
# and the sweep's random.
#
#   experiments/baseline_replay.sh OLD_SWEEP OUT [ALGO [SCENARIO]]
#   experiments/baseline_replay.sh runs/table3 runs/replay dqn P6-E3
#
# The training command is the sweep's (experiments/table3.toml), with today's defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=$1
OUT=$2
ALGO=${3:-dqn}
SCENARIO=${4:-P6-E3}
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-200}
# shellcheck source=experiments/record_once.sh
. experiments/record_once.sh
mkdir -p "$OUT"
WORLD=(--map grid3x3 --scenario "$SCENARIO" --detail agents --max-steps 800)
cell=grid3x3_${SCENARIO}_${ALGO}_swept_s1
train=$OUT/$cell.train
if [ ! -f "$train/done" ]; then
  resume=()
  [ -d "$train" ] && resume=(--resume)
  $T record "${WORLD[@]}" --capture swept --algo "$ALGO" --epochs 80 --seed 1 \
    --episodes-per-epoch 2 --updates-per-epoch 100 --test-episodes 1 "${resume[@]}" \
    --out "$train" | tail -1
  touch "$train/done"
fi
EVAL=("${WORLD[@]}" --capture point --episodes 100 --seed 7)
new=$OUT/$cell.shared-replay.eval-point  # a name of its own beside the sweep's
record_once "$new" "${EVAL[@]}" --checkpoint "$train"
record_once "$OUT/$cell.untrained-point" "${EVAL[@]}" --checkpoint "$train/checkpoints/epoch_00000"
old=$OLD/$cell.eval-point
rnd=$OLD/grid3x3_${SCENARIO}_random_swept_s1.eval-point
echo "## grid3x3 $SCENARIO $ALGO, point capture: the shared replay defaults against the old ones"
# one report per DQN run: a report pools the runs of one algorithm and cell
$T report "$new" "$OUT/$cell.untrained-point" "$rnd" --paper --no-cache
echo "## the sweep's run, at the old defaults"
$T report "$old" --paper --no-cache
# each row minus the new run, over the same episode seeds
$T report "$new" "$old" "$OUT/$cell.untrained-point" "$rnd" \
  --paired "$(basename "$new")" --no-cache
$T report "$train" --learning 10 --no-cache
