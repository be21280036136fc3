#!/usr/bin/env bash
# bench record's overhead, this checkout against an older commit, in alternating runs
# (issue 17, line 2): each round runs benchmarks/record_runs.py once (20 greedy grid3x3
# P6-E3 episodes, each played with and without recording) in a worktree of OLD, then
# here. The machine's noise moves a whole run's episode times by tens of per cent, so
# compare the rounds side by side and the writer's own time, not one figure.
#
#   benchmarks/record_ab.sh OLD_COMMIT [ROUNDS] [DETAIL] [BASELINE_DETAIL]
#   (defaults: 3 rounds, recording at agents against agents; about 45 s a run)
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=$1; ROUNDS=${2:-3}; DETAIL=${3:-agents}; BASE=${4:-agents}
PY=$PWD/.venv/bin/python
WT=$(mktemp -d)/old
git worktree add -q --detach "$WT" "$OLD"
trap 'git worktree remove --force "$WT"' EXIT
echo "old: $(git -C "$WT" log --oneline -1)"
echo "new: $(git log --oneline -1)$(git diff --quiet || echo ' (with uncommitted changes)')"
for r in $(seq 1 "$ROUNDS"); do
  for which in old new; do
    dir=$PWD; [ "$which" = old ] && dir=$WT
    line=$(cd "$dir" && PYTHONPATH=$dir "$PY" benchmarks/record_runs.py --runs 1 --episodes 20 \
      --detail "$DETAIL" --baseline-detail "$BASE" | head -1)
    echo "round $r $which: ${line#run 1 }"
  done
done
