#!/usr/bin/env bash
# Table III's baseline rows are one training seed each, and three of their defaults
# (TD3-DMAP's logit L2, PPO's F lr, T3OMVP's lr) were chosen on that seed's evaluation.
# Do the rows hold for other training seeds? Seeds 2 and 3 of every baseline in one cell,
# trained by the Table III spec at its budget (session 18):
#
#   pepcrl-tools sweep experiments/table3.toml --out runs/seeds-s18 --workers 2 \
#     --set 'grid.maps=["grid3x3"]' --set 'grid.scenarios=["P6-E3"]' \
#     --set 'grid.algorithms=["dqn","ddpg","maddpg","td3-dmap","ppo","t3omvp"]' \
#     --set 'grid.seeds=[2,3]' --set 'eval.capture=["point"]'
#
# Then this script: for each algorithm and training seed, the sweep's evaluation of the
# final checkpoint (<cell>.eval-point) and an evaluation of its untrained checkpoint
# (epoch 0) over the same 100 point-capture episodes (--seed 7), random on them too, and
# experiments/seeds_table.py over all of it: per-seed and pooled SR, the spread over
# seeds, and each trained group paired against random and against its own untrained
# checkpoints; then the turns each trained policy takes (experiments/action_shares.py).
#
#   experiments/baseline_seeds.sh OUT SWEEP_DIR...
#   experiments/baseline_seeds.sh runs/seeds-ctx runs/table3-s15 runs/table3-s16 \
#     runs/table3-s17 runs/seeds-s18
#
# A cell is taken from the last SWEEP_DIR that has it (seed 1 of TD3-DMAP and PPO from
# table3-s16, of T3OMVP from table3-s17: their cells at today's defaults).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=$1
shift
SWEEPS=("$@")
MAP=${MAP:-grid3x3}
SC=${SC:-P6-E3}
SEEDS=${SEEDS:-"1 2 3"}
ALGOS=${ALGOS:-"dqn ddpg maddpg td3-dmap ppo t3omvp"}
WORKERS=${WORKERS:-1}
T=.venv/bin/pepcrl-tools
mkdir -p "$OUT"
# shellcheck source=experiments/record_once.sh
. experiments/record_once.sh
EVAL=(--map "$MAP" --scenario "$SC" --capture point --detail agents --max-steps 800
      --episodes 100 --seed 7 --workers "$WORKERS")
cell() {  # the last sweep folder holding cell $1
  local found=
  for s in "${SWEEPS[@]}"; do [ -d "$s/$1.train" ] && found=$s/$1; done
  [ -n "$found" ] || { echo "no sweep folder has $1.train" >&2; exit 1; }
  echo "$found"
}
random=$OUT/${MAP}_${SC}_random_point
record_once "$random" "${EVAL[@]}" --algo random
args=(--random "$random")
all_trained=()
for algo in $ALGOS; do
  trained=() untrained=()
  for seed in $SEEDS; do
    c=$(cell "${MAP}_${SC}_${algo}_swept_s${seed}")
    [ -d "$c.eval-point" ] || { echo "$c.eval-point: not evaluated yet" >&2; exit 1; }
    u=$OUT/${MAP}_${SC}_${algo}_s${seed}_untrained_point
    record_once "$u" "${EVAL[@]}" --checkpoint "$c.train/checkpoints/epoch_00000"
    trained+=("$c.eval-point")
    untrained+=("$u")
  done
  args+=(--group "$algo=$(IFS=,; echo "${trained[*]}")"
         --group "$algo-untrained=$(IFS=,; echo "${untrained[*]}")"
         --vs "$algo=$algo-untrained")
  all_trained+=("${trained[@]}")
done
echo "## $MAP $SC, point capture, training seeds $SEEDS (eval --seed 7, 100 episodes each)"
.venv/bin/python experiments/seeds_table.py "${args[@]}"
echo "## the turns each trained policy takes (a collapsed one keeps to one or two)"
.venv/bin/python experiments/action_shares.py "${all_trained[@]}" --episodes 100
