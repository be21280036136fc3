#!/usr/bin/env bash
# Brief training of each baseline on grid3x3 P6-E3 and its evaluation under both
# capture rules, beside random on the same episode seeds (issue 13, "Must show" 3).
# The budget is what a shared 2-core machine allowed, not pepcrl's: see the README.
#   experiments/baselines_grid3x3.sh OUT [EPOCHS] [EVAL_EPISODES]
# Two chains of three algorithms run side by side (2 processes at a time).
set -euo pipefail
OUT=${1:?usage: baselines_grid3x3.sh OUT [EPOCHS] [EVAL_EPISODES]}
EPOCHS=${2:-10}
EVAL=${3:-100}
BIN=${BIN:-.venv/bin/pepcrl-tools}
mkdir -p "$OUT"

chain() {
  for algo in "$@"; do
    if [ "$algo" = random ]; then
      for rule in swept point; do
        rm -rf "$OUT/eval-random-$rule"
        $BIN record --map grid3x3 --scenario P6-E3 --algo random --episodes "$EVAL" \
          --seed 7 --capture "$rule" --detail agents --out "$OUT/eval-random-$rule"
      done
      continue
    fi
    # a finished training run is kept (the script can be rerun with other EVAL counts)
    if [ ! -d "$OUT/train-$algo/checkpoints/epoch_$(printf %05d $((EPOCHS - 1)))" ]; then
      rm -rf "$OUT/train-$algo"
      $BIN record --map grid3x3 --scenario P6-E3 --algo "$algo" --epochs "$EPOCHS" --seed 1 \
        --updates-per-epoch 50 --episodes-per-epoch 2 --test-episodes 1 --detail agents \
        --out "$OUT/train-$algo"
    fi
    for rule in swept point; do
      rm -rf "$OUT/eval-$algo-$rule"
      $BIN record --map grid3x3 --scenario P6-E3 --checkpoint "$OUT/train-$algo" \
        --episodes "$EVAL" --seed 7 --capture "$rule" --detail agents \
        --out "$OUT/eval-$algo-$rule"
    done
  done
}

chain dqn ddpg maddpg random > "$OUT/chain-a.log" 2>&1 &
chain ppo td3-dmap t3omvp > "$OUT/chain-b.log" 2>&1 &
wait
echo "done: $OUT"
