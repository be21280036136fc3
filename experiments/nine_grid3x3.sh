#!/usr/bin/env bash
# Issue 13, must-show 3: Table III's nine algorithms on grid3x3 P6-E3 at one training
# budget (the README's training command: 80 epochs, seed 1), each final checkpoint and
# its untrained one (epoch 0) evaluated over the same 100 episodes (--seed 7) under both
# capture rules, beside random and greedy: `report --paper`, and the paired differences
# against random, per rule. Nothing is trained or recorded here; the runs come from
#
#   EPOCHS=80 WORKERS=1 experiments/baselines_grid3x3.sh BASE       (the six baselines)
#   ALGO=A SEEDS=1 EPOCHS=80 experiments/learning.sh SWEPT          (A = pepcrl, a-mvp, b-mvp)
#   CAPTURE=point ALGO=A SEEDS=1 EPOCHS=80 experiments/learning.sh POINT   (the same
#       training runs linked into POINT, evaluated under the point rule)
#
#   experiments/nine_grid3x3.sh BASE SWEPT POINT > experiments/baselines-logs/nine-80.log
set -euo pipefail
cd "$(dirname "$0")/.."
BASE=${1:?baselines folder}
SWEPT=${2:?learning.sh folder, swept}
POINT=${3:?learning.sh folder, point}
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-160}
for rule in swept point; do
  learn=$SWEPT
  [ "$rule" = point ] && learn=$POINT
  final=() untrained=()
  for a in dqn ppo ddpg maddpg td3-dmap t3omvp; do
    [ -d "$BASE/$rule/eval-$a" ] && final+=("$BASE/$rule/eval-$a")
    [ -d "$BASE/$rule/eval-$a-untrained" ] && untrained+=("$BASE/$rule/eval-$a-untrained")
  done
  for a in pepcrl a-mvp b-mvp; do
    [ -d "$learn/eval-$a-s1" ] && final+=("$learn/eval-$a-s1")
    [ -d "$learn/eval-$a-s1-untrained" ] && untrained+=("$learn/eval-$a-s1-untrained")
  done
  ref=("$BASE/$rule/eval-random" "$learn/eval-greedy")
  echo "== capture $rule: the final checkpoints, Table III beside the paper's"
  $T report "${final[@]}" "${ref[@]}" --paper --format md --no-cache
  echo "== capture $rule: final checkpoints - random, paired over the same episode seeds"
  $T report "${final[@]}" "${ref[@]}" --paired eval-random --no-cache
  echo "== capture $rule: the untrained checkpoints (epoch 0) - random, paired"
  $T report "${untrained[@]}" "$BASE/$rule/eval-random" --paired eval-random --no-cache
  echo "== capture $rule: each final checkpoint - its untrained one, paired"
  for run in "${final[@]}"; do
    [ -d "$run-untrained" ] || continue
    $T report "$run" "$run-untrained" --paired "$(basename "$run")-untrained" --no-cache
  done
done
