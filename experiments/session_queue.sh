#!/usr/bin/env bash
# The runs behind the closing note's grid3x3 P6-E3 figures (issues 12 and 13), in the
# order that gives the most figures first if the session ends early: all at the README's
# training budget (80 epochs, seed 1 for every algorithm, seeds 2-3 for pepcrl last),
# each final checkpoint over 100 episodes (--seed 7) under both capture rules, untrained
# checkpoints and random beside them. T3OMVP trains alone on one core beside the rest (its
# learner is one torch thread); the others use --workers 2.
#
#   experiments/session_queue.sh [OUT=runs] > runs/queue.log 2>&1
#
# Folders: OUT/base80 (the six baselines, experiments/baselines_grid3x3.sh), OUT/rh
# (pepcrl, a-mvp, b-mvp under swept, experiments/learning.sh), OUT/rh-point (the same
# training runs linked in, evaluated under point). Logs: OUT/*.log. Finished runs are kept,
# so a rerun only adds what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs}
T=.venv/bin/pepcrl-tools
mkdir -p "$OUT/base80"
t3=$OUT/base80/train-t3omvp
if [ ! -d "$t3/checkpoints/epoch_00079" ]; then
  rm -rf "$t3"
  ( /usr/bin/time -f "train train-t3omvp: %e s wall" $T record --map grid3x3 --scenario P6-E3 \
      --capture swept --algo t3omvp --epochs 80 --seed 1 --workers 1 --detail agents \
      --out "$t3" > "$OUT/t3omvp.log" 2>&1 ) &
fi
fixes() {  # what was tried for the baselines below random at 80 epochs (PPO, MADDPG):
  # variants at the same budget, in folders of their own (the report keys rows by
  # algorithm and would pool a variant with the first run), beside random.
  # PPO's defaults before session 7 (lr 3e-4, 4 passes per update): below random. The
  # variant that fixed it (lr 1e-3, 10 passes) is its default since, the run in OUT/base80.
  ALGOS=ppo TAG=-lr3e-4-ep4 EXTRA="--set dqn.lr=3e-4 --set algo.update_epochs=4" EPOCHS=80 \
    WORKERS=2 FIX=" " UNTRAINED=0 experiments/baselines_grid3x3.sh "$1/base80-ppo-old" \
    > "$1/base80-ppo-old.log" 2>&1
  ALGOS=maddpg TAG=-l2e-2 EXTRA="--set algo.logit_l2=0.01" EPOCHS=80 WORKERS=2 FIX=" " \
    UNTRAINED=0 experiments/baselines_grid3x3.sh "$1/base80-maddpg-fix" \
    > "$1/base80-maddpg-fix.log" 2>&1
  # the L2 fix left maddpg level with random: a tenth of the step size beside it
  ALGOS=maddpg TAG=-l2e-2-lr1e-4 EXTRA="--set algo.logit_l2=0.01 --set dqn.lr=1e-4" EPOCHS=80 \
    WORKERS=2 FIX=" " UNTRAINED=0 experiments/baselines_grid3x3.sh "$1/base80-maddpg-fix2" \
    > "$1/base80-maddpg-fix2.log" 2>&1
}
learn() {  # learn ALGO SEEDS [CAPTURE]
  ALGO=$1 SEEDS=$2 CAPTURE=${3:-swept} EPOCHS=80 WORKERS=2 experiments/learning.sh \
    "$OUT/rh${3:+-$3}" >> "$OUT/rh-$1${3:+-$3}.log" 2>&1
}
learn pepcrl 1
ALGOS="dqn ppo ddpg maddpg td3-dmap" EPOCHS=80 WORKERS=2 FIX=" " UNTRAINED=0 \
  experiments/baselines_grid3x3.sh "$OUT/base80" > "$OUT/base80-five.log" 2>&1
learn a-mvp 1
learn b-mvp 1
while pgrep -f "algo t3omvp" > /dev/null; do sleep 20; done
EPOCHS=80 WORKERS=2 FIX=" " experiments/baselines_grid3x3.sh "$OUT/base80" \
  > "$OUT/base80-all.log" 2>&1
mkdir -p "$OUT/rh-point"
for a in pepcrl a-mvp b-mvp; do
  ln -sfn "../rh/$a-s1" "$OUT/rh-point/$a-s1"
  learn "$a" 1 point
done
experiments/nine_grid3x3.sh "$OUT/base80" "$OUT/rh" "$OUT/rh-point" > "$OUT/nine-80.log" 2>&1
learn pepcrl "1 2 3"
fixes "$OUT"
echo "queue done"
