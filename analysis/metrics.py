"""The paper's Table III metrics, one Polars function each.

Every function takes the reader's episode table (``recorders.episodes_frame``, one
row per complete episode, already filtered to the kind being reported) and returns a
LazyFrame with one row per group::

    algo, map_name, scenario, metric, value, ci_low, ci_high, n

``n`` is the number of episodes in the group; ``ci_low``/``ci_high`` bound the 95 %
confidence interval (methods in :mod:`analysis.stats`); with fewer than two
episodes the standard deviations and the t-intervals are null.

Definitions (per group of episodes e = 1..n):

* **AR**: mean over episodes of ``reward_mean``, the episode's per-step reward
  averaged over pursuers (sum of every pursuer's rewards / (steps · N)).
  95 % CI: Student t.
* **SDR**: sample standard deviation (ddof = 1) of the same per-episode values.
  95 % CI: chi-square.
* **ATS**: mean over episodes of the episode length, where an unsuccessful episode
  counts as the step limit (``step_limit`` column, the run's ``max_steps``; 800 when
  absent). 95 % CI: Student t.
* **SDTS**: sample standard deviation (ddof = 1) of those lengths. 95 % CI: chi-square.
* **SR**: share of episodes with ``success`` (every evader captured within the
  step limit). 95 % CI: Wilson score.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import polars as pl

from analysis.stats import Z975, sd_ci_factors, t_half_width_factor

Metric = Literal["AR", "SDR", "ATS", "SDTS", "SR"]
METRICS: tuple[Metric, ...] = ("AR", "SDR", "ATS", "SDTS", "SR")
GROUP: tuple[str, ...] = ("algo", "map_name", "scenario")
DEFAULT_STEP_LIMIT = 800
"""The paper's st (Table I), used when an episode table has no ``step_limit`` column."""

OUT_SCHEMA = {
    "metric": pl.String,
    "value": pl.Float64,
    "ci_low": pl.Float64,
    "ci_high": pl.Float64,
    "n": pl.UInt32,
}


def _finish(grouped: pl.LazyFrame, metric: Metric, by: Sequence[str]) -> pl.LazyFrame:
    return grouped.select(
        *by,
        pl.lit(metric, dtype=pl.String).alias("metric"),
        pl.col("value").cast(pl.Float64),
        pl.col("ci_low").cast(pl.Float64).fill_nan(None),
        pl.col("ci_high").cast(pl.Float64).fill_nan(None),
        pl.col("n").cast(pl.UInt32),
    ).sort(list(by))


def _t_factor() -> pl.Expr:
    return pl.col("n").map_batches(
        lambda s: pl.Series(t_half_width_factor(s.to_numpy()), dtype=pl.Float64),
        return_dtype=pl.Float64,
        is_elementwise=True,
    )


def _sd_factor(upper: bool) -> pl.Expr:
    return pl.col("n").map_batches(
        lambda s: pl.Series(sd_ci_factors(s.to_numpy(), upper), dtype=pl.Float64),
        return_dtype=pl.Float64,
        is_elementwise=True,
    )


def _mean_metric(
    episodes: pl.LazyFrame, x: pl.Expr, metric: Metric, by: Sequence[str]
) -> pl.LazyFrame:
    return _finish(
        episodes.group_by(list(by))
        .agg(x.mean().alias("value"), x.std(ddof=1).alias("sd"), pl.len().alias("n"))
        .with_columns(half=pl.col("sd") * _t_factor())
        .with_columns(
            ci_low=pl.col("value") - pl.col("half"), ci_high=pl.col("value") + pl.col("half")
        ),
        metric,
        by,
    )


def _sd_metric(
    episodes: pl.LazyFrame, x: pl.Expr, metric: Metric, by: Sequence[str]
) -> pl.LazyFrame:
    return _finish(
        episodes.group_by(list(by))
        .agg(x.std(ddof=1).alias("value"), pl.len().alias("n"))
        .with_columns(
            ci_low=pl.col("value") * _sd_factor(upper=False),
            ci_high=pl.col("value") * _sd_factor(upper=True),
        ),
        metric,
        by,
    )


def episode_steps(episodes: pl.LazyFrame, step_limit: int = DEFAULT_STEP_LIMIT) -> pl.Expr:
    """Episode length for ATS: ``steps`` if successful, else the step limit."""
    limit = (
        pl.col("step_limit")
        if "step_limit" in episodes.collect_schema().names()
        else pl.lit(step_limit)
    )
    return pl.when(pl.col("success")).then(pl.col("steps")).otherwise(limit).cast(pl.Float64)


def average_reward(episodes: pl.LazyFrame, by: Sequence[str] = GROUP) -> pl.LazyFrame:
    """AR: mean of the episodes' per-step, per-pursuer reward; t-interval."""
    return _mean_metric(episodes, pl.col("reward_mean").cast(pl.Float64), "AR", by)


def reward_std(episodes: pl.LazyFrame, by: Sequence[str] = GROUP) -> pl.LazyFrame:
    """SDR: sample standard deviation of the episodes' per-step reward; chi-square CI."""
    return _sd_metric(episodes, pl.col("reward_mean").cast(pl.Float64), "SDR", by)


def average_steps(
    episodes: pl.LazyFrame, by: Sequence[str] = GROUP, step_limit: int = DEFAULT_STEP_LIMIT
) -> pl.LazyFrame:
    """ATS: mean episode length, failures at the step limit; t-interval, cut at 0 (an
    episode length is never negative)."""
    return _mean_metric(episodes, episode_steps(episodes, step_limit), "ATS", by).with_columns(
        pl.col("ci_low").clip(lower_bound=0.0)
    )


def steps_std(
    episodes: pl.LazyFrame, by: Sequence[str] = GROUP, step_limit: int = DEFAULT_STEP_LIMIT
) -> pl.LazyFrame:
    """SDTS: sample standard deviation of those lengths; chi-square CI."""
    return _sd_metric(episodes, episode_steps(episodes, step_limit), "SDTS", by)


def success_rate(episodes: pl.LazyFrame, by: Sequence[str] = GROUP) -> pl.LazyFrame:
    """SR: share of episodes in which every evader was captured; Wilson score interval."""
    z2 = Z975**2
    p, n = pl.col("value"), pl.col("n").cast(pl.Float64)
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = Z975 / (1 + z2 / n) * (p * (1 - p) / n + z2 / (4 * n * n)).sqrt()
    return _finish(
        episodes.group_by(list(by))
        .agg(pl.col("success").cast(pl.Float64).mean().alias("value"), pl.len().alias("n"))
        # the Wilson bounds lie in [0, 1], and are exactly 0 at p = 0 and 1 at p = 1
        # (computed, they come out as 2.8e-17 or 0.9999999999999999)
        .with_columns(
            ci_low=pl.when(p == 0).then(0.0).otherwise((centre - half).clip(0.0, 1.0)),
            ci_high=pl.when(p == 1).then(1.0).otherwise((centre + half).clip(0.0, 1.0)),
        ),
        "SR",
        by,
    )


def metric_table(
    episodes: pl.LazyFrame, by: Sequence[str] = GROUP, step_limit: int = DEFAULT_STEP_LIMIT
) -> pl.LazyFrame:
    """All five metrics, long form, ordered by group then AR, SDR, ATS, SDTS, SR."""
    parts = [
        average_reward(episodes, by),
        reward_std(episodes, by),
        average_steps(episodes, by, step_limit),
        steps_std(episodes, by, step_limit),
        success_rate(episodes, by),
    ]
    order = pl.col("metric").replace_strict(
        {m: i for i, m in enumerate(METRICS)}, return_dtype=pl.UInt8
    )
    return pl.concat(parts, how="vertical").sort([*by, order])


def _per_run(episodes: pl.LazyFrame) -> pl.LazyFrame:
    """A training run's epoch episodes, each run its own group: with a ``run_id`` column,
    ``algo`` reads ``algo [run_id]``."""
    eps = episodes.filter(pl.col("epoch") >= 0)
    if "run_id" in eps.collect_schema().names():
        eps = eps.with_columns(algo=pl.format("{} [{}]", pl.col("algo"), pl.col("run_id")))
    return eps


def overlapping_windows(
    episodes: pl.LazyFrame, window: int, by: Sequence[str] = GROUP
) -> list[str]:
    """The groups (``algo [run_id]`` as :func:`learning_windows` names them, with map and
    scenario) whose epochs span fewer than 2 x ``window``: their first and last windows
    share epochs, so comparing them says less than it seems."""
    eps = _per_run(episodes)
    spans = (
        eps.group_by(list(by))
        .agg((pl.col("epoch").max() - pl.col("epoch").min() + 1).alias("_span"))
        .filter(pl.col("_span") < 2 * window)
        .sort(list(by))
        .collect()
    )
    return [
        f"{' '.join(str(r[c]) for c in by)}: {r['_span']} epochs, so the first and last "
        f"{window} overlap"
        for r in spans.iter_rows(named=True)
    ]


def learning_windows(
    episodes: pl.LazyFrame, window: int = 10, by: Sequence[str] = GROUP
) -> pl.LazyFrame:
    """Has training helped? AR and SR over each group's first and last ``window`` epochs.

    ``episodes`` are a training run's per-epoch episodes (kind ``test``, or ``train``);
    rows whose epoch is negative are ignored. Metric names are ``AR first K``,
    ``AR last K``, ``SR first K`` and ``SR last K`` (same columns and intervals as
    :func:`metric_table`); with fewer than 2K epochs the windows overlap. Each run is
    its own group: with a ``run_id`` column, ``algo`` reads ``algo [run_id]``.
    """
    eps = _per_run(episodes)
    bounds = eps.group_by(list(by)).agg(
        pl.col("epoch").min().alias("_first"), pl.col("epoch").max().alias("_last")
    )
    eps = eps.join(bounds, on=list(by))
    windows = {
        "first": pl.col("epoch") < pl.col("_first") + window,
        "last": pl.col("epoch") > pl.col("_last") - window,
    }
    parts = []
    for name, keep in windows.items():
        chosen = eps.filter(keep)
        for fn, metric in ((average_reward, "AR"), (success_rate, "SR")):
            parts.append(fn(chosen, by).with_columns(metric=pl.lit(f"{metric} {name} {window}")))
    # "AR first" < "AR last" < "SR first" < "SR last"
    return pl.concat(parts, how="vertical").sort([*by, "metric"])
