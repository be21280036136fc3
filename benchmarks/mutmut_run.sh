#!/usr/bin/env bash
# mutmut over the learning maths (by default eq. 8-10 and Δr in agents/priorities.py and
# eq. 14 in sim/reward.py; SOURCES for others), against the learning, agent and world tests.
# It works on a copy of the committed tree in a temporary folder, so the checkout is never
# mutated. Needs `pip install mutmut` (3.x) in .venv.
#   benchmarks/mutmut_run.sh [OUT_DIR]
#   SOURCES="pepcrl_tools/agents pepcrl_tools/sim/reward.py" CHILDREN=2 \
#     benchmarks/mutmut_run.sh OUT_DIR        (issue 12: all of agents/ and the reward)
#   then: .venv/bin/python benchmarks/mutmut_groups.py OUT_DIR/survivor-diffs.txt
#   MUTANTS="$(awk -F: '/survived/ {gsub(/ /, "", $1); print $1}' OLD/survivors.txt)" \
#     SOURCES=... benchmarks/mutmut_run.sh NEW_DIR   (an earlier run's survivors, new tests)
# Only tests that run in this process count (a CLI test's child imports the checkout, not
# the mutants), so the selection is the in-process learning, agent, reward and world tests.
set -euo pipefail
SOURCES=${SOURCES:-"pepcrl_tools/agents/priorities.py pepcrl_tools/sim/reward.py"}
CHILDREN=${CHILDREN:-2}
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OUT=${1:-$(mktemp -d)}
mkdir -p "$OUT/repo"
OUT=$(cd "$OUT" && pwd)  # the run below works inside $OUT/repo: a relative OUT must not break
git -C "$ROOT" archive HEAD | tar -x -C "$OUT/repo"
cd "$OUT/repo"
# every in-process test of the learners, the training loop, the reward and the world that
# takes seconds, not minutes (test_learning_floor.py's 90 s would run again for each
# mutant it reaches); session 10 added the last nine, which runs before it lacked.
# test_training_record.py is left out: its --workers runs start a process pool inside
# mutmut's forked test process, which deadlocks (a futex wait, no CPU), so every mutant
# it reaches would hang until killed and count as a kill it is not.
TESTS=${TESTS:-"test_learning_maths.py test_agents.py test_route_features.py test_baselines.py
  test_baselines_route.py test_targets.py test_heuristics.py test_retrain_offline.py
  test_sim_rules.py test_world.py test_stochastic_acting.py test_greedy_cases.py
  test_training_honesty.py test_layers.py test_agents_sumo.py test_retrain_replay.py
  test_baselines_record.py test_baseline_states.py test_training_schedule.py"}
# the whole tests/ folder is there (some tests import helpers from other test modules);
# only the selected files run
{
echo "[mutmut]"
echo "source_paths=$(echo $SOURCES | sed 's/ /\n    /g')"
cat <<'CFG'
also_copy=pepcrl_tools/
    recorders/
    analysis/
    maps/
CFG
echo "pytest_add_cli_args_test_selection=$(for t in $TESTS; do printf 'tests/%s\n    ' "$t"; done)"
} > setup.cfg
# MUTANTS (names, as mutmut prints them): check only those, e.g. an earlier run's survivors
# against tests added since (a mutant the old tests killed, the new ones kill too)
# shellcheck disable=SC2086
"$ROOT/.venv/bin/mutmut" run --max-children "$CHILDREN" ${MUTANTS:-} > "$OUT/run.log" 2>&1 || true
"$ROOT/.venv/bin/mutmut" results > "$OUT/survivors.txt" 2>/dev/null || true
for m in $(awk -F: '/survived/ {gsub(/ /, "", $1); print $1}' "$OUT/survivors.txt"); do
  # a mutant whose diff has no +/- line (a removed argument on a line of its own) must not
  # end the loop: grep finding nothing is not an error here
  echo "== $m"; "$ROOT/.venv/bin/mutmut" show "$m" 2>/dev/null | grep '^[-+] ' || true
done > "$OUT/survivor-diffs.txt"
echo "$(grep -c survived "$OUT/survivors.txt") survivors; diffs in $OUT/survivor-diffs.txt"
