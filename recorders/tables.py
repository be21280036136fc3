"""The Polars frames of any set of runs: one row per episode, or per pursuer and step.

:func:`episodes_frame` and :func:`steps_frame` take run folders, log files, or folders
of run folders, and return LazyFrames with fixed schemas (:data:`EPISODE_SCHEMA`,
:data:`STEP_SCHEMA`); the metrics in ``analysis`` build on them.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from recorders.decode import _merged, _Parts, _rows
from recorders.records import EpisodeRef
from recorders.run import open_run
from recorders.schema import (
    MESSAGES,
)


def _expand(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    items = [paths] if isinstance(paths, (str, Path)) else list(paths)
    out: list[Path] = []
    for p in map(Path, items):
        if p.is_dir() and not (p / "manifest.json").exists() and not any(p.glob("*.mcap")):
            subs = sorted(d for d in p.iterdir() if d.is_dir() and (d / "manifest.json").exists())
            if subs:
                out.extend(subs)
                continue
        out.append(p)
    return out


EPISODE_SCHEMA = {
    "run_id": pl.String,
    "file": pl.String,
    "episode_id": pl.Int64,
    "kind": pl.String,
    "epoch": pl.Int64,
    "seed": pl.Int64,
    "map_name": pl.String,
    "scenario": pl.String,
    "n_pursuers": pl.Int64,
    "n_evaders": pl.Int64,
    "algo": pl.String,
    "steps": pl.Int64,
    "success": pl.Boolean,
    "reward_mean": pl.Float64,
    "teleports": pl.Int64,
    "agent_teleports": pl.Int64,
    "pursuer_still_steps": pl.Int64,
    "collisions": pl.Int64,
    "background_unjams": pl.Int64,
}


def episodes_frame(paths: str | Path | Iterable[str | Path]) -> pl.LazyFrame:
    """One row per complete episode over runs/files. ``reward_mean`` is the per-step
    reward averaged over pursuers: sum over steps and pursuers / (steps * N)."""
    rows: dict[str, list[Any]] = {k: [] for k in EPISODE_SCHEMA}
    for p in _expand(paths):
        for e in open_run(p).episodes:
            denom = e.steps * e.n_pursuers
            rows["run_id"].append(e.run_id)
            rows["file"].append(str(e.file))
            rows["episode_id"].append(e.episode_id)
            rows["kind"].append(e.kind)
            rows["epoch"].append(e.epoch)
            rows["seed"].append(e.seed)
            rows["map_name"].append(e.map_name)
            rows["scenario"].append(e.scenario)
            rows["n_pursuers"].append(e.n_pursuers)
            rows["n_evaders"].append(e.n_evaders)
            rows["algo"].append(e.algo)
            rows["steps"].append(e.steps)
            rows["success"].append(e.success)
            rows["reward_mean"].append(
                float(np.sum(e.reward_per_agent, dtype=np.float64)) / denom if denom else None
            )
            rows["teleports"].append(e.teleports)
            rows["agent_teleports"].append(e.agent_teleports)
            rows["pursuer_still_steps"].append(int(e.pursuer_still_steps.sum()))
            rows["collisions"].append(e.collisions)
            rows["background_unjams"].append(e.background_unjams)
    return pl.DataFrame(rows, schema=EPISODE_SCHEMA).lazy()


STEP_SCHEMA = {
    "run_id": pl.String,
    "episode_id": pl.Int64,
    "kind": pl.String,
    "algo": pl.String,
    "step": pl.Int32,
    "agent": pl.Int32,
    "lane": pl.Int32,
    "pos": pl.Float32,
    "x": pl.Float32,
    "y": pl.Float32,
    "speed": pl.Float32,
    "action": pl.Int8,
    "reward": pl.Float32,
    "target": pl.Int8,
    "distance": pl.Float32,
}


def _steps_table(ref: EpisodeRef, parts: _Parts) -> pl.DataFrame:
    steps, bodies = parts.steps, parts.bodies
    n, t1 = ref.n_pursuers, len(steps)
    rows = t1 * n
    p = _merged(MESSAGES["Step"], bodies).pursuers

    def col(name: str, dtype: Any) -> np.ndarray:
        return _rows(ref, getattr(p, name), dtype, t1, n, f"pursuers.{name}").ravel()

    def const(value: str) -> pl.Series:
        return pl.Series([value], dtype=pl.String).new_from_index(0, rows)

    return pl.DataFrame(
        {
            "run_id": const(ref.run_id),
            "episode_id": np.full(rows, ref.episode_id, np.int64),
            "kind": const(ref.kind),
            "algo": const(ref.algo),
            "step": np.repeat(np.fromiter((s.step for s in steps), np.int32, count=t1), n),
            "agent": np.tile(np.arange(n, dtype=np.int32), t1),
            "lane": col("lane", np.int32),
            "pos": col("pos", np.float32),
            "x": col("x", np.float32),
            "y": col("y", np.float32),
            "speed": col("speed", np.float32),
            "action": col("action", np.int8),
            "reward": col("reward", np.float32),
            "target": col("target", np.int8),
            "distance": col("distance", np.float32),
        },
        schema=STEP_SCHEMA,
    )


def steps_frame(paths: str | Path | Iterable[str | Path]) -> pl.LazyFrame:
    """Long table, one row per (complete episode, frame, pursuer) over runs/files, read in
    one pass per file."""
    parts = [
        table
        for p in _expand(paths)
        for f in open_run(p, collect=_steps_table).files
        for _r, table in f.collected
    ]
    if not parts:
        return pl.DataFrame(schema=STEP_SCHEMA).lazy()
    return pl.concat(parts, how="vertical").lazy()
