#!/usr/bin/env bash
# T3OMVP's whole gradient step (Learner.gradient_step: tokens, states, both agents, mixer,
# backward, Adam) and its per-step decision, in two checkouts, alternating: a 3-epoch
# grid3x3 P6-E3 training run (100 gradient steps) under cProfile in each, ROUNDS times.
#   benchmarks/t3omvp_step_ab.sh OLD_CHECKOUT [ROUNDS]
#   e.g. git worktree add /tmp/old 37a473c && benchmarks/t3omvp_step_ab.sh /tmp/old
# Prints ms per gradient_step, per decision (Policy._q) and per world step for each run.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
OLD=$(cd "$1" && pwd)
ROUNDS=${2:-2}
PY="$ROOT/.venv/bin/python"
TMP=$(mktemp -d)
for r in $(seq "$ROUNDS"); do
  for side in old new; do
    d=$ROOT; [ "$side" = old ] && d=$OLD
    rm -rf "$TMP/run"
    (cd "$d" && PYTHONPATH=$d "$PY" -m cProfile -o "$TMP/$side-$r.prof" -m pepcrl_tools.cli.main \
      record --out "$TMP/run" --map grid3x3 --algo t3omvp --epochs 3 --episodes-per-epoch 2 \
      --test-episodes 1 --updates-per-epoch 50 --max-cap 12 --detail agents > /dev/null 2>&1)
  done
done
"$PY" - "$TMP" "$ROUNDS" <<'PY'
import pstats, sys
tmp, rounds = sys.argv[1], int(sys.argv[2])
want = {("t3omvp.py", "gradient_step"): "gradient step", ("t3omvp.py", "_q"): "decision",
        ("world.py", "step"): "world step"}
print("run     " + "".join(f"{v:>16s}" for v in want.values()) + "   (ms per call)")
for r in range(1, rounds + 1):
    for side in ("old", "new"):
        st = pstats.Stats(f"{tmp}/{side}-{r}.prof").stats
        got = {want[(f.rsplit("/", 1)[-1], fn)]: v[3] / v[1] * 1e3
               for (f, _, fn), v in st.items() if (f.rsplit("/", 1)[-1], fn) in want}
        print(f"{side} {r}   " + "".join(f"{got.get(v, float('nan')):16.1f}" for v in want.values()))
PY
rm -rf "$TMP"
