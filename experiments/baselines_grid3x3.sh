#!/usr/bin/env bash
# Issue 13, must-show 3: train each baseline on grid3x3 P6-E3 with pepcrl's budget (the
# README's training command: 40 epochs, seed 1, 2 workers), evaluate its final checkpoint
# and its untrained one (epoch 0) over 100 episodes (--seed 7) under both capture rules,
# beside random on the same episode seeds, then print `report --paper` and the paired
# differences against random for each rule. Each algorithm in FIX (those that ended below
# random) is trained once more with the fix tried, pepcrl's own `record --epochs`
# defaults (lr 1e-3, tau 0.01, cognition lr 1e-3, |G| 240 entries; run name -fam; its
# untrained checkpoint is the first run's: epoch 0 is saved before any update) and
# evaluated the same way.
#
#   experiments/baselines_grid3x3.sh [OUT_DIR] > experiments/baselines-logs/LOG 2>&1
#   ALGOS="ddpg" TAG=-lr1e-4 EXTRA="--set dqn.lr=1e-4" experiments/baselines_grid3x3.sh runs/baselines
#
# One process at a time (each with --workers 2: 2 CPUs in all). A file OUT_DIR/HOLD
# pauses the script before its next command until it is removed. Finished runs are kept,
# so a rerun only adds what is missing and prints the reports again.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/baselines}
ALGOS=${ALGOS:-"dqn ppo ddpg maddpg td3-dmap t3omvp"}
TAG=${TAG:-}       # suffix of the run names (a variant, e.g. -lr1e-4)
EXTRA=${EXTRA:-}   # training overrides, e.g. EXTRA="--set dqn.lr=1e-4"
FIX=${FIX:-"dqn"}
FIX_ARGS=${FIX_ARGS:-"--max-cap 240 --set dqn.lr=1e-3 --set dqn.tau=0.01 --set cognition.lr=1e-3"}
EPOCHS=${EPOCHS:-40}
WORKERS=${WORKERS:-2}
EVAL_EPISODES=${EVAL_EPISODES:-100}
RULES=${RULES:-"swept point"}
MAP=grid3x3
SCENARIO=P6-E3
ALSO=${ALSO:-}     # other swept eval runs for the reports (e.g. pepcrl's, same seeds)
UNTRAINED=${UNTRAINED:-1}  # 0: leave the untrained checkpoints' evaluations for a later call
T=.venv/bin/pepcrl-tools
export COLUMNS=${COLUMNS:-160}  # rich tables unwrapped in the log
mkdir -p "$OUT"

hold() { while [ -e "$OUT/HOLD" ]; do sleep 5; done; }

evaluate() {  # evaluate GROUP NAME ALGO_OR_CHECKPOINT_ARGS...: OUT/RULE<GROUP>/eval-NAME
  local group=$1 name=$2 rule
  shift 2
  for rule in $RULES; do
    local dir="$OUT/$rule$group/eval-$name"
    mkdir -p "$(dirname "$dir")"
    [ -d "$dir" ] && continue
    hold
    /usr/bin/time -f "eval $name $rule: %e s wall" \
      $T record --map $MAP --scenario $SCENARIO --capture "$rule" --episodes "$EVAL_EPISODES" \
        --workers "$WORKERS" --seed 7 --detail agents "$@" --out "$dir"
  done
}

train() {  # train NAME ALGO EXTRA_ARGS...
  local run="$OUT/train-$1" algo=$2
  shift 2
  if [ ! -d "$run/checkpoints/epoch_$(printf %05d $((EPOCHS - 1)))" ]; then
    rm -rf "$run"
    hold
    /usr/bin/time -f "train $(basename "$run"): %e s wall" \
      $T record --map $MAP --scenario $SCENARIO --capture swept --algo "$algo" \
        --epochs "$EPOCHS" --seed 1 --workers "$WORKERS" --detail agents "$@" --out "$run"
  fi
}

untrained() {  # untrained ALGO [RULES]: its epoch-0 checkpoint (saved before any update)
  RULES=${2:-$RULES} evaluate "" "$1$TAG-untrained" \
    --checkpoint "$OUT/train-$1$TAG/checkpoints/epoch_00000"
}

# most figures first (a shared machine may not give the whole list its time): each
# algorithm trained and its final checkpoint under both rules; then the fixes; then the
# untrained checkpoints, under the first rule for all before the others
if [ -z "${REPORT_ONLY:-}" ]; then  # REPORT_ONLY=1: print the reports of what is there
evaluate "" random --algo random
for algo in $ALGOS; do
  # shellcheck disable=SC2086
  train "$algo$TAG" "$algo" $EXTRA
  evaluate "" "$algo$TAG" --checkpoint "$OUT/train-$algo$TAG"
done
for algo in $FIX; do
  # shellcheck disable=SC2086
  train "$algo-fam" "$algo" $FIX_ARGS
  # its own table: the report keys rows by algorithm and would pool it with the first run
  evaluate -fix "$algo-fam" --checkpoint "$OUT/train-$algo-fam"
done
if [ "$UNTRAINED" = 1 ]; then
  for algo in $ALGOS; do
    untrained "$algo" "${RULES%% *}"
  done
  for algo in $ALGOS; do
    untrained "$algo"
  done
fi
fi
for rule in $RULES; do
  also=()
  # shellcheck disable=SC2206
  [ "$rule" = swept ] && also=($ALSO)
  echo "== capture $rule: Table III beside the paper's"
  $T report "$OUT/$rule"/eval-* "${also[@]}" --paper --format md --no-cache
  echo "== capture $rule: paired differences (row - random) over the same episode seeds"
  $T report "$OUT/$rule"/eval-* "${also[@]}" --paired eval-random --no-cache
  [ -d "$OUT/$rule-fix" ] || continue
  echo "== capture $rule: the fix tried ($FIX_ARGS) for $FIX, beside random"
  $T report "$OUT/$rule-fix"/eval-* "$OUT/$rule/eval-random" --paper --format md --no-cache
  $T report "$OUT/$rule-fix"/eval-* "$OUT/$rule/eval-random" --paired eval-random --no-cache
done
for run in "$OUT"/train-*; do
  $T report "$run" --learning 10 --no-cache || true
done
