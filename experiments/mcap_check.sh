#!/usr/bin/env bash
# Must-show 6 of issue 15: every .mcap under the given folders passes `rerun mcap check`,
# and every run folder still opens in `pepcrl-tools view` (its first complete episode
# saved as an .rrd in a temporary folder). Prints one line per file and a tally.
#   experiments/mcap_check.sh runs/demo-* /tmp/old-logs
set -u
BIN=$(dirname "$(readlink -f "$0")")/../.venv/bin
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
files=0; ok=0; runs=0; viewed=0
while IFS= read -r -d '' f; do
  files=$((files + 1))
  if out=$("$BIN/rerun" mcap check "$f" 2>&1); then ok=$((ok + 1)); echo "check ok    $f"
  else echo "check FAIL  $f: $(echo "$out" | tail -1)"; fi
done < <(find "$@" -name '*.mcap' -print0 | sort -z)
while IFS= read -r -d '' m; do
  run=$(dirname "$m"); runs=$((runs + 1))
  if "$BIN/pepcrl-tools" view "$run" --save "$tmp/r$runs.rrd" >/dev/null 2>"$tmp/err"; then
    viewed=$((viewed + 1)); echo "view ok     $run"
  else echo "view FAIL   $run: $(tail -1 "$tmp/err")"; fi
done < <(find "$@" -name 'part-00000.mcap' -print0 | sort -z)
echo "rerun mcap check: $ok of $files files pass; view: $viewed of $runs runs open"
