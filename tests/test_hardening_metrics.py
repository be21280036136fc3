"""Metric intervals stay inside what the metric can be: SR's Wilson bounds in [0, 1]
without float dust (the CSV showed 0.9999999999999999), ATS's lower bound never below 0."""

from __future__ import annotations

import polars as pl
import pytest

from analysis.metrics import average_steps, success_rate


def _episodes(n: int, success: bool, steps: list[int]) -> pl.LazyFrame:
    return pl.DataFrame({
        "algo": ["g"] * n, "map_name": ["m"] * n, "scenario": ["s"] * n,
        "success": [success] * n, "steps": steps,
    }).lazy()  # fmt: skip


@pytest.mark.parametrize("n", [2, 3, 5, 7, 10, 20, 33])
def test_sr_bounds_are_exact_at_all_and_none(n: int) -> None:
    full = success_rate(_episodes(n, True, [10] * n)).collect()
    assert full["ci_high"][0] == 1.0 and 0 < full["ci_low"][0] < 1
    none = success_rate(_episodes(n, False, [800] * n)).collect()
    assert none["ci_low"][0] == 0.0 and 0 < none["ci_high"][0] < 1


def test_ats_interval_is_not_negative() -> None:
    table = average_steps(_episodes(3, True, [5, 400, 800])).collect()
    assert table["ci_low"][0] == 0.0 and table["ci_high"][0] > table["value"][0]
