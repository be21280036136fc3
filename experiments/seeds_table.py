"""Several training seeds of each algorithm in one cell, against random and its untrained
checkpoints, over the same evaluation episodes.

    .venv/bin/python experiments/seeds_table.py --random DIR \\
        --group dqn=S1,S2,S3 --group dqn-untrained=U1,U2,U3 [--vs dqn=dqn-untrained] ...

Each ``--group NAME=DIR,DIR,...`` is one evaluation run folder per training seed, all
recorded with the same ``--seed`` (so the same reset seeds, the same episodes), in
training-seed order. Printed per group:

* each training seed's SR (its 100 episodes, Wilson 95 % interval) and AR;
* SR and AR pooled over every seed's episodes (Wilson / t intervals over 300 episodes
  for 3 seeds: the episodes' spread only, as if the seeds were fixed);
* the seeds' own spread: the mean of the per-seed SR with a t interval over the seeds
  (2 degrees of freedom for 3 seeds), which is what a new training seed may give;
* paired against random: per reset seed, the group's success (and AR) averaged over its
  training seeds minus random's on the same episode, a t interval over the episodes;
* ``--vs A=B``: group A against group B paired per training seed and reset seed (the
  i-th run of A with the i-th of B, e.g. a trained seed with its own untrained
  checkpoint), averaged over training seeds per reset seed, a t interval over episodes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import polars as pl

from analysis.load import load_episodes
from analysis.stats import mean_interval, wilson_interval


def episodes(run: Path) -> pl.DataFrame:
    """reset seed -> success (0/1) and AR, the run's evaluation episodes."""
    loaded = load_episodes([run], use_cache=False)
    if loaded.problems:
        raise SystemExit(f"{run}: {loaded.problems[0]}")
    df = loaded.episodes.filter(pl.col("kind") == "eval").collect()
    if df.is_empty():
        raise SystemExit(f"{run}: no evaluation episodes")
    return df.select(
        pl.col("seed"),
        pl.col("success").cast(pl.Float64).alias("sr"),
        pl.col("reward_mean").cast(pl.Float64).alias("ar"),
    ).sort("seed")


def stack(runs: list[Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(reset seeds, success[seed_run, episode], AR[seed_run, episode]) over the reset
    seeds every run has."""
    frames = [episodes(r) for r in runs]
    common = sorted(set.intersection(*(set(f["seed"].to_list()) for f in frames)))
    sr = np.array([f.filter(pl.col("seed").is_in(common))["sr"].to_numpy() for f in frames])
    ar = np.array([f.filter(pl.col("seed").is_in(common))["ar"].to_numpy() for f in frames])
    return np.array(common), sr, ar


def fmt(m: float, lo: float, hi: float, digits: int = 2) -> str:
    return f"{m:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--random", type=Path, required=True)
    ap.add_argument("--group", action="append", default=[], metavar="NAME=DIR,DIR,...")
    ap.add_argument("--vs", action="append", default=[], metavar="A=B")
    args = ap.parse_args()
    groups: dict[str, list[Path]] = {}
    for g in args.group:
        name, _, dirs = g.partition("=")
        groups[name] = [Path(d) for d in dirs.split(",") if d]
    rseeds, rsr, rar = stack([args.random])
    data = {name: stack(runs) for name, runs in groups.items()}
    print(f"random: {len(rseeds)} episodes, SR {rsr.mean():.2f}, AR {rar.mean():.2f}")
    head = ("group", "seeds", "SR per seed", "SR pooled [95 %]", "SR over seeds [t]",
            "AR pooled [95 %]", "ΔSR vs random", "ΔAR vs random")  # fmt: skip
    print(" | ".join(head))
    for name, (seeds, sr, ar) in data.items():
        k, n = float(sr.sum()), sr.size
        lo, hi = wilson_interval(k, n)
        per_seed = sr.mean(axis=1)
        s_m, s_lo, s_hi = mean_interval(per_seed)
        a_m, a_lo, a_hi = mean_interval(ar.ravel())
        both = np.intersect1d(seeds, rseeds)
        pick = np.isin(seeds, both)
        rpick = np.isin(rseeds, both)
        d_sr = sr[:, pick].mean(axis=0) - rsr[0, rpick]
        d_ar = ar[:, pick].mean(axis=0) - rar[0, rpick]
        print(" | ".join((
            name, str(sr.shape[0]), " ".join(f"{x:.2f}" for x in per_seed),
            f"{k / n:.2f} [{lo:.2f}, {hi:.2f}] (n {n})",
            f"{s_m:.2f} [{s_lo:.2f}, {s_hi:.2f}]",
            f"{a_m:.2f} [{a_lo:.2f}, {a_hi:.2f}]",
            fmt(*mean_interval(d_sr)) + f" ({len(d_sr)} pairs)",
            fmt(*mean_interval(d_ar)),
        )))  # fmt: skip
    for pair in args.vs:
        a, _, b = pair.partition("=")
        (sa, sra, ara), (sb, srb, arb) = data[a], data[b]
        if sra.shape[0] != srb.shape[0]:
            raise SystemExit(f"--vs {pair}: {sra.shape[0]} runs against {srb.shape[0]}")
        both = np.intersect1d(sa, sb)
        pa, pb = np.isin(sa, both), np.isin(sb, both)
        d_sr = (sra[:, pa] - srb[:, pb]).mean(axis=0)
        d_ar = (ara[:, pa] - arb[:, pb]).mean(axis=0)
        per_seed = (sra[:, pa] - srb[:, pb]).mean(axis=1)
        print(f"{a} - {b}: ΔSR {fmt(*mean_interval(d_sr))}, ΔAR {fmt(*mean_interval(d_ar))} "
              f"({len(both)} pairs, {sra.shape[0]} seed pairs; ΔSR per seed "
              f"{' '.join(f'{x:+.2f}' for x in per_seed)})")  # fmt: skip


if __name__ == "__main__":
    main()
