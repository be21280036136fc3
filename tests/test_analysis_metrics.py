"""Each Table III metric on a hand-made episode table, and the CI critical values."""

from __future__ import annotations

import math

import polars as pl
import pytest
from polars.testing import assert_frame_equal

from analysis.metrics import (
    average_reward,
    average_steps,
    metric_table,
    reward_std,
    steps_std,
    success_rate,
)
from analysis.paper import with_paper
from analysis.stats import chi2_quantile, t_critical

# Two groups: 'a' has 4 episodes, 'b' has 1 (too few for a standard deviation).
EPISODES = pl.LazyFrame(
    {
        "algo": ["a", "a", "a", "a", "b"],
        "map_name": ["tiny"] * 5,
        "scenario": ["P3-E1"] * 5,
        "reward_mean": [1.0, 2.0, 3.0, 6.0, 0.5],
        "steps": [10, 20, 37, 30, 5],
        "success": [True, True, False, True, True],
        "step_limit": [40, 40, 40, 40, 40],
    }
)
KEYS = {"algo": ["a", "b"], "map_name": ["tiny", "tiny"], "scenario": ["P3-E1", "P3-E1"]}
T3 = 3.182446305284263  # t(0.975, 3)
CHI_LO, CHI_HI = 0.2157952826238, 9.348403604496  # chi-square(0.025, 3), (0.975, 3)


def expected(metric: str, value, low, high, n) -> pl.DataFrame:  # type: ignore[no-untyped-def]
    return pl.DataFrame(
        {**KEYS, "metric": [metric] * 2, "value": value, "ci_low": low, "ci_high": high, "n": n},
        schema_overrides={"value": pl.Float64, "ci_low": pl.Float64, "ci_high": pl.Float64,
                          "n": pl.UInt32},
    )


def test_average_reward_is_mean_with_t_interval() -> None:
    sd = math.sqrt(((1 - 3) ** 2 + (2 - 3) ** 2 + 0 + (6 - 3) ** 2) / 3)
    half = T3 * sd / 2
    want = expected("AR", [3.0, 0.5], [3 - half, None], [3 + half, None], [4, 1])
    assert_frame_equal(average_reward(EPISODES).collect(), want)


def test_reward_std_is_sample_sd_with_chi_square_interval() -> None:
    sd = math.sqrt(14 / 3)
    want = expected(
        "SDR", [sd, None], [sd * math.sqrt(3 / CHI_HI), None], [sd * math.sqrt(3 / CHI_LO), None],
        [4, 1],
    )
    assert_frame_equal(reward_std(EPISODES).collect(), want, rel_tol=1e-9)


def test_average_steps_counts_failures_at_the_step_limit() -> None:
    lengths = [10, 20, 40, 30]  # the unsuccessful episode (37 steps) counts as 40
    mean = sum(lengths) / 4
    sd = math.sqrt(sum((x - mean) ** 2 for x in lengths) / 3)
    half = T3 * sd / 2
    want = expected("ATS", [mean, 5.0], [mean - half, None], [mean + half, None], [4, 1])
    assert_frame_equal(average_steps(EPISODES).collect(), want)


def test_average_steps_defaults_to_800_without_a_step_limit_column() -> None:
    out = average_steps(EPISODES.drop("step_limit")).collect()
    assert out["value"][0] == (10 + 20 + 800 + 30) / 4


def test_steps_std_is_sample_sd_of_the_counted_lengths() -> None:
    lengths = [10, 20, 40, 30]
    sd = math.sqrt(sum((x - 25) ** 2 for x in lengths) / 3)
    want = expected(
        "SDTS", [sd, None], [sd * math.sqrt(3 / CHI_HI), None], [sd * math.sqrt(3 / CHI_LO), None],
        [4, 1],
    )
    assert_frame_equal(steps_std(EPISODES).collect(), want, rel_tol=1e-9)


def test_success_rate_with_wilson_interval() -> None:
    z = 1.959963984540054

    def wilson(k: int, n: int) -> tuple[float, float]:
        p = k / n
        c = (p + z * z / (2 * n)) / (1 + z * z / n)
        h = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        return c - h, c + h

    (a_lo, a_hi), (b_lo, b_hi) = wilson(3, 4), wilson(1, 1)
    want = expected("SR", [0.75, 1.0], [a_lo, b_lo], [a_hi, b_hi], [4, 1])
    assert_frame_equal(success_rate(EPISODES).collect(), want)
    assert 0.30 < a_lo < 0.31 and 0.95 < a_hi < 0.96  # 0.3006, 0.9544


def test_metric_table_orders_five_metrics_per_group() -> None:
    out = metric_table(EPISODES).collect()
    assert out["metric"].to_list() == ["AR", "SDR", "ATS", "SDTS", "SR"] * 2
    assert out["n"].to_list() == [4] * 5 + [1] * 5


def test_paper_figures_join_by_mapped_names() -> None:
    eps = pl.LazyFrame(
        {"algo": ["pepcrl", "greedy"], "map_name": ["city", "city"], "scenario": ["P6-E3"] * 2,
         "reward_mean": [1.0, 1.0], "steps": [5, 5], "success": [True, True]}
    )
    out = with_paper(metric_table(eps)).collect()
    sr = out.filter(pl.col("metric") == "SR")
    assert sr["paper"].to_list() == [None, 0.68]  # greedy has none; realmap PEPCRL-MVP 0.68


@pytest.mark.parametrize(
    ("df", "t"), [(1, 12.706204736), (2, 4.302652730), (9, 2.262157163), (29, 2.045229642),
                  (99, 1.984216952), (1000, 1.962339081)]
)
def test_t_critical_matches_tables(df: int, t: float) -> None:
    assert t_critical(df) == pytest.approx(t, abs=1e-8)


@pytest.mark.parametrize(
    ("df", "lo", "hi"), [(1, 0.0009820691, 5.023886187), (3, CHI_LO, CHI_HI),
                         (10, 3.246972780, 20.483177351), (99, 73.361080191, 128.421988644)]
)
def test_chi2_quantiles_match_tables(df: int, lo: float, hi: float) -> None:
    assert chi2_quantile(0.025, df) == pytest.approx(lo, rel=1e-7)
    assert chi2_quantile(0.975, df) == pytest.approx(hi, rel=1e-7)


def test_learning_windows_compare_first_and_last_epochs() -> None:
    from analysis.metrics import learning_windows

    # epochs 0..5, two test episodes each; windows of 2 epochs: 0-1 and 4-5
    epochs = [e for e in range(6) for _ in range(2)]
    reward = [1.0, 3.0, 2.0, 2.0, 9.0, 9.0, 9.0, 9.0, 5.0, 7.0, 6.0, 6.0]
    success = [False, False, False, True, True, True, True, True, True, True, True, False]
    eps = pl.LazyFrame(
        {
            "algo": ["pepcrl"] * 12 + ["pepcrl"],
            "map_name": ["grid3x3"] * 13,
            "scenario": ["P6-E3"] * 13,
            "epoch": [*epochs, -1],  # a negative epoch is not a training epoch
            "reward_mean": [*reward, 100.0],
            "success": [*success, True],
            "steps": [5] * 13,
        }
    )
    out = learning_windows(eps, window=2).collect()
    assert out["algo"].unique().to_list() == ["pepcrl"]
    # two runs of one algorithm stay apart
    two = pl.concat([eps.with_columns(run_id=pl.lit("a")), eps.with_columns(run_id=pl.lit("b"))])
    assert sorted(learning_windows(two, window=2).collect()["algo"].unique()) == [
        "pepcrl [a]", "pepcrl [b]",
    ]  # fmt: skip
    got = dict(zip(out["metric"], zip(out["value"], out["n"], strict=True), strict=True))
    assert got["AR first 2"] == (pytest.approx(2.0), 4)
    assert got["AR last 2"] == (pytest.approx(6.0), 4)
    assert got["SR first 2"] == (pytest.approx(0.25), 4)
    assert got["SR last 2"] == (pytest.approx(0.75), 4)
    assert out["metric"].to_list() == ["AR first 2", "AR last 2", "SR first 2", "SR last 2"]
    sd = math.sqrt(sum((x - 2.0) ** 2 for x in (1, 3, 2, 2)) / 3)
    first = out.filter(pl.col("metric") == "AR first 2")
    assert first["ci_high"][0] == pytest.approx(2.0 + t_critical(3) * sd / 2)
