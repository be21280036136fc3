#!/usr/bin/env bash
# One Table III cell trained and evaluated by hand, at the sweep's budget: grid3x3, 80
# epochs of 2 training and 1 test episodes, 100 updates an epoch, swept capture for
# training, then 100 point-capture evaluation episodes from seed 7 (experiments/table3.toml).
# Extra arguments go to the training command (e.g. --set dqn.lr=1e-4). A finished step is
# not run again.
#
#   experiments/cell_run.sh RUN ALGO SCENARIO SEED [RECORD_ARGS ...]
#   (writes RUN.train, RUN.eval-point and their .log files)
set -euo pipefail
cd "$(dirname "$0")/.."
RUN=$1; ALGO=$2; SC=$3; SEED=$4; shift 4
T=.venv/bin/pepcrl-tools
W=(--map grid3x3 --scenario "$SC" --detail agents --max-steps 800)
[ -f "$RUN.train/done" ] || {
  $T record "${W[@]}" --capture swept --algo "$ALGO" --epochs 80 --seed "$SEED" \
    --episodes-per-epoch 2 --updates-per-epoch 100 --test-episodes 1 "$@" \
    --out "$RUN.train" > "$RUN.train.log" 2>&1
  touch "$RUN.train/done"
}
[ -d "$RUN.eval-point" ] || $T record "${W[@]}" --capture point --episodes 100 --seed 7 \
  --checkpoint "$RUN.train" --out "$RUN.eval-point" > "$RUN.eval.log" 2>&1
