#!/usr/bin/env bash
# mutmut over the learning maths that has no SUMO in it (eq. 8-10 and Δr in
# agents/priorities.py, eq. 14 in sim/reward.py), against the learning and world tests.
# It works on a copy of the committed tree in a temporary folder, so the checkout is never
# mutated. Needs `pip install mutmut` (3.x) in .venv.
#   benchmarks/mutmut_run.sh [OUT_DIR]
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=${1:-$(mktemp -d)}
mkdir -p "$OUT/repo"
git -C "$ROOT" archive HEAD | tar -x -C "$OUT/repo"
cd "$OUT/repo"
mv tests all-tests && mkdir tests
cp all-tests/test_learning_maths.py all-tests/test_agents.py all-tests/test_sim_rules.py \
   all-tests/test_world.py tests/
cat > setup.cfg <<'CFG'
[mutmut]
source_paths=pepcrl_tools/agents/priorities.py
    pepcrl_tools/sim/reward.py
also_copy=pepcrl_tools/
    recorders/
    analysis/
    maps/
pytest_add_cli_args_test_selection=tests/
CFG
"$ROOT/.venv/bin/mutmut" run --max-children 2 > "$OUT/run.log" 2>&1 || true
"$ROOT/.venv/bin/mutmut" results > "$OUT/survivors.txt" 2>/dev/null || true
for m in $(awk -F: '/survived/ {gsub(/ /, "", $1); print $1}' "$OUT/survivors.txt"); do
  echo "== $m"; "$ROOT/.venv/bin/mutmut" show "$m" 2>/dev/null | grep '^[-+] '
done > "$OUT/survivor-diffs.txt"
echo "$(grep -c survived "$OUT/survivors.txt") survivors; diffs in $OUT/survivor-diffs.txt"
