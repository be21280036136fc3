#!/bin/sh
# bench env ratios of two checkouts (e.g. a worktree of the commit before a change, and
# this one), in alternating rounds on the same machine: OLD NEW [ROUNDS] [MAPS...]
# Uses this checkout's .venv; each side imports its own code (PYTHONPATH). Ends with each
# side's median, min and max over the rounds (env_ab_summary.py).
set -e
old=$(cd "$1" && pwd); new=$(cd "$2" && pwd); rounds=${3:-3}; shift 3 || shift $#
here=$(cd "$(dirname "$0")/.." && pwd)
log=$(mktemp)
for r in $(seq "$rounds"); do
  for side in "$old" "$new"; do
    (cd "$side" && PYTHONPATH="$side" nice -n 10 "$here/.venv/bin/python" \
      "$here/benchmarks/env_rounds.py" --rounds 1 --label "$(basename "$side")" "$@")
  done
done > "$log"
cat "$log"
"$here/.venv/bin/python" "$here/benchmarks/env_ab_summary.py" "$log"
rm -f "$log"
