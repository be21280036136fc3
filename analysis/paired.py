"""Paired comparisons: each run against a reference run over the same episode seeds.

Two evaluations recorded with the same ``--seed`` play the same episodes (the same
reset seeds, so the same background traffic and evader routes). Their difference per
episode removes most of the between-episode variance that an unpaired comparison of
two AR intervals keeps: a paired 95 % t interval on the per-seed differences of the
per-step reward (AR), the steps (ATS, a failure counting at the step limit as the
report does) and success (SR, as a mean of 0/1 differences).

Runs are told apart by their folder (``file``'s parent) and labelled ``algo [run]``,
``run`` being the folder's name, or as many of its last path parts as tell it apart from
another folder of the same name (``probe-a/eval-pepcrl-s3``). Only seeds present in both
runs (same map and scenario) are compared; the number of pairs is reported.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl

from analysis.stats import mean_interval

PAIRED_METRICS = ("AR", "ATS", "SR")


def run_names(folders: list[str]) -> dict[str, str]:
    """Each run folder's shortest trailing path (its name, then parent/name, ...) that no
    other folder among ``folders`` shares."""
    parts = {f: Path(f).parts for f in set(folders)}
    out = {}
    for f, p in parts.items():
        k = 1
        while k < len(p) and any(q[-k:] == p[-k:] for g, q in parts.items() if g != f):
            k += 1
        out[f] = "/".join(p[-k:])
    return out


def _runs(frame: pl.DataFrame) -> list[str]:
    folders = [str(Path(f).parent) for f in frame["file"].to_list()]
    names = run_names(folders)
    return [names[f] for f in folders]


def run_label(frame: pl.DataFrame) -> pl.Series:
    """``algo [run]`` per row (module doc)."""
    names = _runs(frame)
    return pl.Series("label", [f"{a} [{n}]" for a, n in zip(frame["algo"], names, strict=True)])


def paired_table(episodes: pl.DataFrame, reference: str) -> pl.DataFrame:
    """One row per (other run, metric): mean paired difference (other − reference), its
    95 % t interval and the number of pairs. ``reference`` is a run folder name (or a
    label ``algo [name]``) among the episodes' runs."""
    eps = episodes.with_columns(run_label(episodes), run=pl.Series(_runs(episodes)))
    eps = eps.with_columns(
        _steps=pl.when(pl.col("success")).then(pl.col("steps")).otherwise(pl.col("step_limit")),
        _ar=pl.col("reward_mean").cast(pl.Float64),
        _sr=pl.col("success").cast(pl.Float64),
    )
    ref_rows = eps.filter((pl.col("run") == reference) | (pl.col("label") == reference))
    if ref_rows.is_empty():
        runs = ", ".join(sorted(set(eps["run"].to_list())))
        raise ValueError(f"--paired {reference!r}: not among the runs ({runs})")
    ref_label = ref_rows["label"][0]
    keys = ["map_name", "scenario", "seed"]
    ref = ref_rows.select(*keys, "_ar", "_steps", "_sr").unique(keys, keep="first")
    out: list[dict[str, object]] = []
    for label in sorted(set(eps["label"].to_list()) - {ref_label}):
        other = eps.filter(pl.col("label") == label).unique(keys, keep="first")
        joined = other.join(ref, on=keys, suffix="_ref")
        for metric, col in (("AR", "_ar"), ("ATS", "_steps"), ("SR", "_sr")):
            d = (joined[col] - joined[f"{col}_ref"]).to_numpy().astype(np.float64)
            if len(d) == 0:
                continue
            mean, lo, hi = mean_interval(d)
            out.append(
                {"run": label, "vs": ref_label, "metric": f"Δ{metric}", "mean": mean,
                 "ci_low": lo, "ci_high": hi, "pairs": len(d)}
            )  # fmt: skip
    schema = {"run": pl.String, "vs": pl.String, "metric": pl.String, "mean": pl.Float64,
              "ci_low": pl.Float64, "ci_high": pl.Float64, "pairs": pl.Int64}  # fmt: skip
    if not out:
        raise ValueError(f"--paired {reference!r}: no other run shares its episode seeds")
    return pl.DataFrame(out, schema=schema)
