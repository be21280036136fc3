"""Episode tables from recorded runs, through ``recorders``' reader, with a Parquet cache.

:func:`load_episodes` turns run folders and ``.mcap`` files into one lazy episode
table: the reader's ``episodes_frame`` columns plus ``step_limit`` (the episode's own
``SimConfig.max_steps`` from its recorded sim config, else the run manifest's
``max_steps``, else 800), and what makes results comparable: ``map_sha256`` (the
network's content hash), ``n_background``, ``capture_rule`` and ``sim_setting`` (the
episode's other SimConfig fields as canonical JSON, without ``detail``, which changes
only what is logged).

Cache
-----
One Parquet file per log file, under ``cache_dir`` (default ``$PEPCRL_CACHE`` or
``~/.cache/pepcrl-tools/episodes``), named by the file's *cache key*: the sha256 of
the file size, its first MiB and its last MiB (the whole file when it is under 2 MiB),
and the reader's schema version and this cache's format version. Logs are append-only,
so a file that grows or is rewritten gets a new key; a change in the middle of a
file over 2 MiB that keeps its size would not, which no recorder does. Files the reader
reports problems for (partial episodes, a cut end) are never cached, so their warning
comes back every time; a damaged file is skipped and named. On a hit the log is not
opened at all: the table is ``scan_parquet`` over the cached files, so filters and
column selections reach the Parquet reader and nothing is loaded until collected.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from recorders import LogError, episodes_frame, open_run
from recorders.schema import SCHEMA_VERSION

log = logging.getLogger(__name__)

CACHE_FORMAT = "2"
"""Bumped whenever the cached table's columns or their meaning change."""
_EDGE = 1 << 20
DEFAULT_STEP_LIMIT = 800


def default_cache_dir() -> Path:
    env = os.environ.get("PEPCRL_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "pepcrl-tools" / "episodes"


def cache_key(path: Path) -> str:
    """sha256 over size, first and last MiB, schema and cache format (see module doc)."""
    h = hashlib.sha256()
    size = path.stat().st_size
    h.update(f"pepcrl-episodes {CACHE_FORMAT} {SCHEMA_VERSION} {size}\n".encode())
    with path.open("rb") as f:
        if size <= 2 * _EDGE:
            h.update(f.read())
        else:
            h.update(f.read(_EDGE))
            f.seek(size - _EDGE)
            h.update(f.read(_EDGE))
    return h.hexdigest()


@dataclass
class Loaded:
    """The episode table of a set of runs, and what the reader could not use."""

    episodes: pl.LazyFrame
    problems: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    cache_hits: int = 0


def log_files(paths: Iterable[str | Path]) -> Iterator[Path]:
    """The ``.mcap`` files of runs: a file as is, a run folder's files, or the runs one
    level below a folder that holds run folders."""
    for p in map(Path, paths):
        if p.is_file():
            yield p
            continue
        if not p.is_dir():
            raise LogError(f"{p}: no such file or folder")
        own = sorted(p.glob("*.mcap"))
        if own or (p / "manifest.json").exists():
            yield from own
            continue
        subs = sorted(d for d in p.iterdir() if d.is_dir() and any(d.glob("*.mcap")))
        if not subs:
            raise LogError(f"{p}: not a run folder (no manifest.json and no .mcap files)")
        for d in subs:
            yield from sorted(d.glob("*.mcap"))


UNTRAINED_MARK = " (0 updates)"
"""Appended to ``algo`` for evaluations whose checkpoint had no learner update."""


def _find_max_steps(obj: Any) -> int | None:
    if isinstance(obj, dict):
        if isinstance(obj.get("max_steps"), int):
            return int(obj["max_steps"])
        for v in obj.values():
            found = _find_max_steps(v)
            if found is not None:
                return found
    return None


def _file_table(path: Path) -> tuple[pl.DataFrame | None, list[str]]:
    """The episode rows of one log file with ``step_limit``, and the reader's problems."""
    try:
        run = open_run(path)
    except LogError as exc:
        return None, [str(exc)]
    manifest_limit = _find_max_steps(run.manifest)
    limits = {
        e.episode_id: _find_max_steps(e.sim_config) or manifest_limit or DEFAULT_STEP_LIMIT
        for e in run.episodes
    }
    keys = {e.episode_id: _comparable(e, run.manifest) for e in run.episodes}
    rows = episodes_frame([path]).collect()
    if run.manifest.get("checkpoint_updates") == 0:
        # an evaluation of a checkpoint saved before any learner update: say so in every row
        rows = rows.with_columns(algo=pl.col("algo") + UNTRAINED_MARK)
    ids = pl.col("episode_id")
    rows = rows.with_columns(
        step_limit=ids.replace_strict(limits, default=DEFAULT_STEP_LIMIT, return_dtype=pl.Int64),
        file=pl.lit(str(path)),
        **{
            name: ids.replace_strict(
                {k: v[i] for k, v in keys.items()}, default=None, return_dtype=dtype
            )
            for i, (name, dtype) in enumerate(COMPARABLE.items())
        },
    )
    return rows, list(run.problems)


COMPARABLE = {
    "map_sha256": pl.String,
    "n_background": pl.Int64,
    "capture_rule": pl.String,
    "sim_setting": pl.String,
}
"""Columns that key the report's rows besides algo and scenario (module doc)."""
_NOT_A_SETTING = frozenset({"n_background", "capture_rule", "detail"})


def _comparable(ep: Any, manifest: dict[str, Any]) -> tuple[str, int | None, str, str]:
    """(map hash, background count, capture rule, other SimConfig fields as JSON)."""
    sim = dict(ep.sim_config or {})
    bg = sim.get("n_background")
    if bg is None:
        bg = manifest.get("n_background")
    rule = str(sim.get("capture_rule") or "swept")
    rest = {k: v for k, v in sim.items() if k not in _NOT_A_SETTING}
    return ep.map_sha256, None if bg is None else int(bg), rule, json.dumps(rest, sort_keys=True)


def load_episodes(
    paths: Iterable[str | Path],
    *,
    cache_dir: Path | None = None,
    use_cache: bool = True,
    on_file: Callable[[int, int], None] | None = None,
) -> Loaded:
    """One lazy episode table over every complete episode of ``paths``.

    ``on_file(done, total)`` is called after each log file (for a progress bar)."""
    cache = cache_dir or default_cache_dir()
    files = list(dict.fromkeys(f.resolve() for f in log_files(paths)))
    problems: list[str] = []
    cached: dict[str, str] = {}
    """cache entry -> the log file it stands for"""
    fresh: list[pl.DataFrame] = []
    hits = 0
    for done, f in enumerate(files, 1):
        if on_file is not None and done > 1:
            on_file(done - 1, len(files))
        key = cache_key(f) if use_cache else ""
        entry = cache / f"{key}.parquet"
        if use_cache and entry.is_file():
            hits += 1
            cached[str(entry)] = str(f)
            continue
        table, probs = _file_table(f)
        problems += probs
        if table is None:
            continue
        if use_cache and not probs:
            cache.mkdir(parents=True, exist_ok=True)
            tmp = entry.with_suffix(f".{os.getpid()}.tmp")
            table.write_parquet(tmp)
            os.replace(tmp, entry)
            cached[str(entry)] = str(f)
        else:
            fresh.append(table)
    if on_file is not None and files:
        on_file(len(files), len(files))
    parts = [t.lazy() for t in fresh]
    if cached:
        # one scan over every cache entry; ``file`` names the log as found now
        scan = pl.scan_parquet(list(cached), include_file_paths="_entry")
        parts.insert(0, scan.with_columns(
            file=pl.col("_entry").replace_strict(cached, return_dtype=pl.String)
        ).drop("_entry"))
    if parts:
        frame = pl.concat(parts, how="vertical_relaxed")
    else:
        frame = episodes_frame([]).with_columns(
            step_limit=pl.lit(None, dtype=pl.Int64),
            file=pl.lit(None, dtype=pl.String),
            **{name: pl.lit(None, dtype=dtype) for name, dtype in COMPARABLE.items()},
        )
    log.debug("%d log files, %d from cache", len(files), hits)
    return Loaded(episodes=frame, problems=problems, files=files, cache_hits=hits)
