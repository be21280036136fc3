#!/usr/bin/env bash
# End to end: the wall time of one `pepcrl-tools record` evaluation run (greedy, 20
# episodes, grid3x3 P6-E3, detail full, one worker) with the code of two checkouts, in
# alternating rounds. (That both write the same bytes is benchmarks/same_bytes.sh's.)
#
#   benchmarks/record_wall_ab.sh OLD_CHECKOUT [ROUNDS [MAP [EPISODES]]]
#
# Uses this checkout's .venv; each side runs from its own folder with its code first on
# PYTHONPATH. Prints each round's seconds and each side's median.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
old=$(cd "$1" && pwd)
rounds=${2:-3}
map=${3:-grid3x3}
episodes=${4:-20}
tmp=$(mktemp -d /tmp/record-wall.XXXXXX)
trap 'rm -rf "$tmp"' EXIT
for r in $(seq "$rounds"); do
  for side in "$old" "$here"; do
    label=$([ "$side" = "$old" ] && echo old || echo new)
    out="$tmp/$label-$r"
    t0=$(date +%s.%N)
    (cd "$side" && PYTHONPATH="$side" "$here/.venv/bin/python" -m pepcrl_tools.cli.main record \
      --map "$map" --scenario P6-E3 --algo greedy --episodes "$episodes" --seed 7 \
      --workers 1 --out "$out" > /dev/null 2>&1)
    t1=$(date +%s.%N)
    printf 'round %s %s %.2f s (load %s)\n' "$r" "$label" "$(echo "$t1 - $t0" | bc)" \
      "$(cut -d' ' -f1 /proc/loadavg)"
  done
done | tee "$tmp/log"
for label in old new; do
  grep " $label " "$tmp/log" | awk -v l="$label" '{print $4}' | sort -n \
    | awk -v l="$label" '{a[NR]=$1} END {print l " median " a[int((NR+1)/2)] " s over " NR " rounds (min " a[1] ", max " a[NR] ")"}'
done
