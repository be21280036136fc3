#!/usr/bin/env bash
# Issue 17's clock figures in one sitting, each command's output in a log under LOG_DIR
# with the command, the time, the commit and the load average above it. Take them on a
# quiet machine (nothing else running): the load moves whole runs by tens of per cent.
#
#   benchmarks/hot_path_figures.sh OLD_CHECKOUT [LOG_DIR [TAG]]
#
# OLD_CHECKOUT is a checkout of the commit to compare with (git worktree or clone); it
# runs with this checkout's .venv and its own code first on PYTHONPATH.
#   env-ab-TAG.log           bench env ratios, OLD and this checkout in alternating rounds
#   env-TAG.log              bench env over the three maps (3 rounds), the step's parts
#   step-floor-TAG.log       the libsumo calls outside simulationStep, and the ceiling
#   record-overhead-TAG.log  bench record, 3 runs of 20 episodes, at each detail pairing
#   writer-parts-TAG.log     the recorded pass's writer time by part
#   profile-TAG.log          bench env --profile on grid3x3, OLD's code, then this one's
#   step-sections-TAG.log    each side's own benchmarks/step_sections.py, grid3x3 and city
set -euo pipefail
cd "$(dirname "$0")/.."
OLD=$(cd "$1" && pwd)
OUT=${2:-experiments/bench-logs}
TAG=${3:-$(date -u +%Y%m%d)}
PY=.venv/bin/python
export COLUMNS=${COLUMNS:-200}
mkdir -p "$OUT"
say() {  # LOG COMMAND...: the command's header and output, appended to LOG
  local log=$1; shift
  {
    echo "\$ $* ($(date -u +%FT%TZ), commit $(git rev-parse --short HEAD), load $(cut -d' ' -f1 /proc/loadavg))"
    "$@"
  } >> "$log" 2>&1
}
say "$OUT/env-ab-$TAG.log" benchmarks/env_ab.sh "$OLD" . 3
say "$OUT/env-$TAG.log" .venv/bin/pepcrl-tools bench env grid3x3 grid4x5 city --rounds 3
for m in grid3x3 grid4x5 city; do
  say "$OUT/env-$TAG.log" $PY benchmarks/step_sections.py "$m" agents
done
for m in grid3x3 grid4x5 city; do
  for d in agents full; do
    say "$OUT/step-floor-$TAG.log" $PY benchmarks/step_floor.py "$m" "$d"
  done
done
for pair in "agents agents" "full agents" "full full"; do
  set -- $pair
  say "$OUT/record-overhead-$TAG.log" $PY benchmarks/record_runs.py --runs 3 --episodes 20 \
    --detail "$1" --baseline-detail "$2"
done
say "$OUT/writer-parts-$TAG.log" $PY benchmarks/writer_parts.py --episodes 20
for side in "$OLD" "$PWD"; do  # (from its folder: python -m puts the folder first)
  say "$OUT/profile-$TAG.log" env -C "$side" PYTHONPATH="$side" "$PWD/$PY" -m \
    pepcrl_tools.cli.main bench env grid3x3 --profile --rounds 3
done
for m in grid3x3 city; do
  for side in "$OLD" "$PWD"; do
    say "$OUT/step-sections-$TAG.log" env -C "$side" PYTHONPATH="$side" "$PWD/$PY" \
      benchmarks/step_sections.py "$m" agents
  done
done
echo "logs in $OUT: env-ab-$TAG.log env-$TAG.log step-floor-$TAG.log record-overhead-$TAG.log writer-parts-$TAG.log profile-$TAG.log step-sections-$TAG.log"
