"""The paper's published Table III, shipped as ``analysis/data/table3.csv``, and the
mapping from our names to the paper's.

Maps: ``grid3x3`` and ``grid4x5`` are the same names; our ``city`` stands in for the
paper's Beijing map, ``realmap``. Algorithms: ``pepcrl`` is PEPCRL-MVP; the others
match case-insensitively (``a-mvp`` is A-MVP, ``td3-dmap`` is TD3-DMAP, ...). Our
heuristics (``greedy``, ``random``) and any other name have no paper figures.
"""

from __future__ import annotations

from importlib import resources

import polars as pl

MAP_TO_PAPER = {"grid3x3": "grid3x3", "grid4x5": "grid4x5", "city": "realmap"}
ALGO_TO_PAPER = {
    "pepcrl": "PEPCRL-MVP",
    "pepcrl-mvp": "PEPCRL-MVP",
    "a-mvp": "A-MVP",
    "b-mvp": "B-MVP",
    "dqn": "DQN",
    "ddpg": "DDPG",
    "maddpg": "MADDPG",
    "td3-dmap": "TD3-DMAP",
    "ppo": "PPO",
    "t3omvp": "T3OMVP",
}


def paper_table() -> pl.LazyFrame:
    """Table III, long form: map, scenario, metric, algorithm, value (paper names)."""
    text = resources.files("analysis").joinpath("data/table3.csv").read_bytes()
    return pl.read_csv(
        text,
        schema={
            "map": pl.String,
            "scenario": pl.String,
            "metric": pl.String,
            "algorithm": pl.String,
            "value": pl.Float64,
        },
    ).lazy()


def with_paper(table: pl.LazyFrame) -> pl.LazyFrame:
    """Add a ``paper`` column (null where the paper has no figure) to a metric table."""
    keyed = table.with_columns(
        _map=pl.col("map_name").replace_strict(MAP_TO_PAPER, default=None, return_dtype=pl.String),
        _algo=pl.col("algo")
        .str.to_lowercase()
        .replace_strict(ALGO_TO_PAPER, default=None, return_dtype=pl.String),
    )
    paper = paper_table().select(
        pl.col("map").alias("_map"),
        "scenario",
        "metric",
        pl.col("algorithm").alias("_algo"),
        pl.col("value").alias("paper"),
    )
    return keyed.join(
        paper, on=["_map", "scenario", "metric", "_algo"], how="left", nulls_equal=False,
        maintain_order="left",
    ).drop("_map", "_algo")
