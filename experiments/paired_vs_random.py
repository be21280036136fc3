"""AR of each evaluated algorithm against random, paired over the same episode seeds.

    .venv/bin/python experiments/paired_vs_random.py DIR

DIR holds evaluation runs named ``eval-ALGO-RULE`` (experiments/baselines_grid3x3.sh);
each ALGO's episodes are matched by reset seed to ``eval-random-RULE``'s (``record
--seed 7`` gives every algorithm the same seeds). Prints, per capture rule and algorithm,
the episodes paired, AR, random's AR on the same seeds, the mean paired difference with
its 95 % t-interval, and how often the algorithm's episode reward beat random's.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from analysis.stats import t_critical
from recorders import open_run


def per_seed_ar(run_dir: Path) -> dict[int, float]:
    """Reset seed -> the episode's per-step reward averaged over pursuers (AR's unit)."""
    out = {}
    for e in open_run(run_dir).episodes:
        out[int(e.seed)] = float(np.sum(e.reward_per_agent, dtype=np.float64)) / (
            e.steps * e.n_pursuers
        )
    return out


def main(root: Path) -> None:
    for rule in ("swept", "point"):
        base_dir = root / f"eval-random-{rule}"
        if not base_dir.is_dir():
            continue
        base = per_seed_ar(base_dir)
        print(f"capture rule {rule}: random AR {np.mean(list(base.values())):.3f} "
              f"over {len(base)} episodes")  # fmt: skip
        head = ("algo", "n", "AR", "random", "diff", "95% CI", "wins")
        print(" ".join(f"{h:>{w}}" for h, w in zip(head, (9, 4, 8, 8, 8, 19, 5), strict=True)))
        for run_dir in sorted(root.glob(f"eval-*-{rule}")):
            algo = run_dir.name[len("eval-") : -len(rule) - 1]
            if algo == "random":
                continue
            ours = per_seed_ar(run_dir)
            seeds = sorted(set(ours) & set(base))
            a = np.array([ours[s] for s in seeds])
            b = np.array([base[s] for s in seeds])
            d = a - b
            half = t_critical(len(d) - 1) * d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else 0.0
            print(f"{algo:>9} {len(d):>4} {a.mean():>8.3f} {b.mean():>8.3f} {d.mean():>8.3f} "
                  f"[{d.mean() - half:>7.3f}, {d.mean() + half:>7.3f}] "
                  f"{(d > 0).mean():>5.2f}")  # fmt: skip


if __name__ == "__main__":
    main(Path(sys.argv[1]))
