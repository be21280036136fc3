"""Two sweep folders, cell by cell: did the same spec give the same runs?

For every cell finished in both folders (an evaluation run in each):

- training: the same number of epoch checkpoints, and every file of the last epoch's
  checkpoint folder byte for byte the same (sha256);
- every evaluation run present in both (``<cell>.eval``, ``<cell>.eval-point``): the same
  episodes, as (seed, steps, success, mean reward per step), compared exactly.

Run ids, wall times and the git revision differ between two sweeps by design, so log
bytes are not compared. Exit 0 only if every compared cell agrees.

    .venv/bin/python experiments/sweep_same.py runs/table3 runs/table3-s14
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import polars as pl

from recorders.tables import episodes_frame


def _cells(sweep: Path) -> list[str]:
    return [c["id"] for c in json.loads((sweep / "sweep.json").read_text())["cells"]]


def _last_checkpoint(run: Path) -> tuple[int, str, dict[str, str]]:
    """(epochs saved, last epoch's folder name, {file: sha256})."""
    epochs = sorted(p for p in (run / "checkpoints").iterdir() if p.is_dir())
    last = epochs[-1]
    digests = {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(last.iterdir())}
    return len(epochs), last.name, digests


def _episodes(run: Path) -> pl.DataFrame:
    return (
        episodes_frame(run).select("seed", "steps", "success", "reward_mean").sort("seed").collect()
    )


def main() -> int:
    a, b = Path(sys.argv[1]), Path(sys.argv[2])
    both = [c for c in _cells(a) if c in set(_cells(b))]
    bad = 0
    print(f"{len(both)} cells in both {a} and {b}")
    for cell in both:
        evals = [x for x in (".eval", ".eval-point") if (a / f"{cell}{x}").is_dir()
                 and (b / f"{cell}{x}").is_dir()]  # fmt: skip
        if not evals:
            print(f"{cell}: not finished in both")
            continue
        notes = []
        train_a, train_b = a / f"{cell}.train", b / f"{cell}.train"
        if train_a.is_dir() and train_b.is_dir():
            ca, cb = _last_checkpoint(train_a), _last_checkpoint(train_b)
            same = ca == cb
            notes.append(f"train {ca[0]} checkpoints, last {ca[1]}: "
                         f"{'same bytes' if same else 'DIFFERENT'}")  # fmt: skip
            bad += not same
        for suffix in evals:
            ea, eb = a / f"{cell}{suffix}", b / f"{cell}{suffix}"
            da, db = _episodes(ea), _episodes(eb)
            same = da.equals(db)
            notes.append(f"{suffix[1:]} {da.height} episodes, SR {da['success'].mean():.2f}: "
                         f"{'same' if same else 'DIFFERENT'}")  # fmt: skip
            bad += not same
        print(f"{cell}: " + "; ".join(notes))
    print("all the same" if not bad else f"{bad} comparisons differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
