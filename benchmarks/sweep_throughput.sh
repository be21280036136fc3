#!/usr/bin/env bash
# Local processes against Ray on the same sweep (issue 14, "Must show" 6): episodes/s of
# each with 2 workers, Ray's start-up not counted, and their ratio. The machine's load is
# printed before and after: on a shared machine only the ratio within one run means much.
#   benchmarks/sweep_throughput.sh [SPEC] [OUT] [ROUNDS]
# Each round runs both into fresh folders, local first in odd rounds and Ray first in
# even ones, so a load that drifts during the run does not favour one of them.
set -euo pipefail
SPEC=${1:-experiments/throughput.toml}
OUT=${2:-runs/throughput}
ROUNDS=${3:-1}
BIN=${BIN:-.venv/bin/pepcrl-tools}
export RAY_USAGE_STATS_ENABLED=0
mkdir -p "$OUT"
echo "load before: $(uptime)"
for r in $(seq 1 "$ROUNDS"); do
  order="local ray"
  [ $((r % 2)) = 0 ] && order="ray local"
  for ex in $order; do
    rm -rf "$OUT/$ex-$r"
    extra=()
    [ "$ex" = ray ] && extra=(--ray auto)
    $BIN sweep "$SPEC" --out "$OUT/$ex-$r" --workers 2 "${extra[@]}" > "$OUT/$ex-$r.log" 2>&1
    line=$(grep -E 'cells finished' "$OUT/$ex-$r.log")
    echo "round $r $ex: $line"
  done
done
echo "load after: $(uptime)"
.venv/bin/python - "$OUT" "$ROUNDS" <<'PY'
import re, sys
out, rounds = sys.argv[1], int(sys.argv[2])
rate = {}
for r in range(1, rounds + 1):
    for ex in ("local", "ray"):
        text = open(f"{out}/{ex}-{r}.log").read()
        rate[(ex, r)] = float(re.search(r"([0-9.]+) episodes/s", text).group(1))
for r in range(1, rounds + 1):
    a, b = rate[("local", r)], rate[("ray", r)]
    print(f"round {r}: local {a:.3f} episodes/s, ray {b:.3f} episodes/s, ray/local {b / a:.3f}")
local = sum(rate[("local", r)] for r in range(1, rounds + 1)) / rounds
ray = sum(rate[("ray", r)] for r in range(1, rounds + 1)) / rounds
print(f"mean of {rounds} rounds: local {local:.3f}, ray {ray:.3f} episodes/s, ray/local {ray / local:.3f}")
PY
