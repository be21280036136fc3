#!/usr/bin/env bash
# Behaviour unchanged: record the same seeded runs with the code of two commits and
# compare the MCAP files byte for byte (issue 16, must-show 4).
#
#   benchmarks/same_bytes.sh [REV_A [REV_B]]     (default: main and HEAD)
#
# Each revision is exported with `git archive` into a temporary folder and run with this
# checkout's .venv, its own code first on PYTHONPATH (checked). Two things in a log are
# not a function of the seed and are held fixed here: episode summaries' wall_time_s
# (recorded with RunWriter(wall_times=False)) and the run id (the same run folder path for
# both sides). manifest.json is not compared: it holds the git revision and the command.
# Then `rerun mcap check` on REV_B's files. Exit 0 only if all agree.
# Cases: greedy and random evaluation (1 and 2 workers), short pepcrl and dqn training
# runs whose G fills at once (--max-cap 3), so learner updates are recorded and change
# the checkpoints, and an evaluation of pepcrl's last checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-$PWD/.venv/bin/python}
A=${1:-main}
B=${2:-HEAD}
TMP=$(mktemp -d /tmp/same-bytes.XXXXXX)
[ -n "${KEEP:-}" ] || trap 'rm -rf "$TMP"' EXIT; echo "work folder: $TMP" >&2

cat > "$TMP/drive.py" <<'PYEOF'
import os, sys

def run() -> None:
    import pepcrl_tools
    src = os.environ["SAME_BYTES_SRC"]
    if not os.path.realpath(pepcrl_tools.__file__).startswith(os.path.realpath(src)):
        sys.exit(f"pepcrl_tools came from {pepcrl_tools.__file__}, not {src}")
    import recorders.writer as w
    init = w.RunWriter.__init__
    def fixed(self, *a, **k):
        k["wall_times"] = False
        init(self, *a, **k)
    w.RunWriter.__init__ = fixed
    from pepcrl_tools.cli.main import main
    sys.argv = ["pepcrl-tools", *sys.argv[1:]]
    main()

if __name__ == "__main__":  # worker processes (spawn) import this file again
    run()
PYEOF

CASES=(
  "greedy|record --map grid3x3 --scenario P6-E3 --algo greedy --episodes 2 --seed 3 --detail full"
  "greedy-agents|record --map grid3x3 --scenario P6-E3 --algo greedy --episodes 2 --seed 3 --detail agents"
  "random2w|record --map grid3x3 --scenario P6-E3 --algo random --episodes 2 --seed 5 --workers 2 --detail full"
  "pepcrl|record --map tiny --scenario P3-E1 --algo pepcrl --epochs 3 --episodes-per-epoch 1 --max-cap 3 --updates-per-epoch 3 --test-episodes 1 --max-steps 60 --seed 7 --detail full"
  "dqn|record --map tiny --scenario P3-E1 --algo dqn --epochs 3 --episodes-per-epoch 1 --max-cap 3 --updates-per-epoch 3 --test-episodes 1 --max-steps 60 --seed 11 --detail agents"
  "pepcrl-eval|record --map tiny --scenario P3-E1 --checkpoint @CUR@/pepcrl/run --episodes 2 --max-steps 60 --seed 9 --detail full"
)
# @CUR@ is the folder of this side's runs: a case may evaluate an earlier case's run.
# Every case names its --detail: record's default changed from full to agents (session
# 22), and a revision on either side of that change then records the same thing.

for side in a b; do
  rev=$A; [ "$side" = b ] && rev=$B
  mkdir -p "$TMP/src-$side" "$TMP/cur"
  git archive "$rev" | tar -x -C "$TMP/src-$side"
  for c in "${CASES[@]}"; do
    name=${c%%|*}; args=${c#*|}; args=${args//@CUR@/$TMP/cur}
    # shellcheck disable=SC2086
    (cd "$TMP/src-$side" && SAME_BYTES_SRC="$TMP/src-$side" PYTHONPATH="$TMP/src-$side" \
      nice -n 10 "$PY" "$TMP/drive.py" $args --out "$TMP/cur/$name/run" >/dev/null)
  done
  # the same paths on both sides: checkpoint records and manifests hold them
  mv "$TMP/cur" "$TMP/out-$side"
done

status=0
for c in "${CASES[@]}"; do
  name=${c%%|*}
  files=$(cd "$TMP/out-a/$name/run" && find . -name '*.mcap' -o -name '*.ckpt' | sort)
  [ "$files" = "$(cd "$TMP/out-b/$name/run" && find . -name '*.mcap' -o -name '*.ckpt' | sort)" ] || { echo "$name: different file lists"; status=1; continue; }
  for f in $files; do
    size=$(stat -c %s "$TMP/out-a/$name/run/$f")
    if cmp -s "$TMP/out-a/$name/run/$f" "$TMP/out-b/$name/run/$f"; then
      echo "$name/${f#./}: identical ($size bytes)"
    else
      echo "$name/${f#./}: DIFFERENT ($(cmp "$TMP/out-a/$name/run/$f" "$TMP/out-b/$name/run/$f" | head -1))"
      status=1
    fi
  done
done
# third-party reader: rerun's own MCAP check on REV_B's files
for f in "$TMP"/out-b/*/run/*.mcap; do
  "$(dirname "$PY")/rerun" mcap check "$f" >/dev/null 2>&1 || { echo "rerun mcap check failed: $f"; status=1; }
done
[ $status = 0 ] && echo "rerun mcap check: ok on $(ls "$TMP"/out-b/*/run/*.mcap | wc -l) files of $B"
[ $status = 0 ] && echo "same bytes: $A == $B" || echo "bytes differ: $A != $B"
exit $status
