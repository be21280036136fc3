"""``bench report``: time ``report`` over many episodes, first from the logs, then from
the Parquet cache.

Without ``--runs`` it writes synthetic runs (:mod:`pepcrl_tools.testing.runs`: genuine log
files with made-up episodes on grid3x3) to a temporary folder, split over four
algorithms, one file per run. Each timing is the whole report: find the files, read or
look up their episode tables, compute the five metrics with CIs and collect. The
first pass uses an empty cache folder; the second reads the same runs again. The
target: the cached report is at least 5x faster.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from pepcrl_tools.cli.common import UserError, cli_errors, console

TARGET_SPEEDUP = 5.0
ALGOS = ("pepcrl", "a-mvp", "b-mvp", "greedy")


@dataclass(kw_only=True)
class ReportBench:
    episodes: int
    files: int
    log_bytes: int
    write_seconds: float
    """Writing the synthetic runs (0 with --runs)."""
    first_seconds: float
    cached_seconds: float
    cache_hits: int

    @property
    def speedup(self) -> float:
        return self.first_seconds / self.cached_seconds if self.cached_seconds > 0 else float("inf")


def _timed_report(runs: list[Path], cache: Path) -> tuple[float, int, int]:
    from analysis.report import build

    t = time.perf_counter()
    rep = build(runs, kind="eval", cache_dir=cache)
    elapsed = time.perf_counter() - t
    return elapsed, int(rep.table["n"].sum()) // 5, rep.loaded.cache_hits


def run(
    *,
    episodes: int = 1000,
    runs_per_algo: int = 5,
    max_steps: int = 200,
    runs: list[Path] | None = None,
    work_dir: Path | None = None,
) -> ReportBench:
    """Write (or take) runs, then time a report without and with the cache."""
    import maps
    from analysis.load import log_files
    from pepcrl_tools.agents import registry
    from pepcrl_tools.testing.runs import SyntheticRun, write_run

    with tempfile.TemporaryDirectory(prefix="bench-report-", dir=work_dir) as tmp:
        root = Path(tmp)
        write_s = 0.0
        if runs is None:
            grid = maps.net_path("grid3x3")
            n_runs = runs_per_algo * len(ALGOS)
            per_run = [episodes // n_runs + (1 if i < episodes % n_runs else 0)
                       for i in range(n_runs)]
            t = time.perf_counter()
            runs = []
            for i, count in enumerate(per_run):
                algo = ALGOS[i % len(ALGOS)]
                spec = SyntheticRun(algo=algo, map_name="grid3x3", scenario="P6-E3",
                                    episodes=count, seed=1000 + i, max_steps=max_steps,
                                    attention=registry.uses_attention(algo))
                runs.append(write_run(root / f"run-{i:03d}-{algo}", grid, spec))
            write_s = time.perf_counter() - t
        files = list(log_files(runs))
        cache = root / "cache"
        first, n, _ = _timed_report(runs, cache)
        cached, n2, hits = _timed_report(runs, cache)
        assert n == n2
        return ReportBench(
            episodes=n, files=len(files), log_bytes=sum(f.stat().st_size for f in files),
            write_seconds=write_s, first_seconds=first, cached_seconds=cached, cache_hits=hits,
        )


@cli_errors
def bench_report(
    episodes: Annotated[
        int, typer.Option(help="Synthetic evaluation episodes in all.", min=1)
    ] = 1000,
    runs_per_algo: Annotated[
        int, typer.Option(help="Synthetic runs (files) per algorithm.", min=1)
    ] = 5,
    max_steps: Annotated[
        int, typer.Option(help="Step limit of the synthetic episodes.", min=2)
    ] = 200,
    runs: Annotated[
        list[Path] | None,
        typer.Option("--runs", help="Time these recorded runs instead.", exists=True),
    ] = None,
) -> None:
    """Report time over many episodes: first from the logs, then from the Parquet cache."""
    if runs is not None and not runs:
        raise UserError("--runs: give at least one run folder")
    with console.status("writing runs and timing the report..."):
        r = run(episodes=episodes, runs_per_algo=runs_per_algo, max_steps=max_steps, runs=runs)
    table = Table(title="bench report: first vs cached")
    for col in ("episodes", "files", "log MB", "first s", "cached s", "speed-up", "target"):
        table.add_column(col, justify="right")
    table.add_row(
        str(r.episodes), str(r.files), f"{r.log_bytes / 1e6:.1f}", f"{r.first_seconds:.3f}",
        f"{r.cached_seconds:.3f}", f"{r.speedup:.1f}x",
        f">= {TARGET_SPEEDUP:g}x " + ("met" if r.speedup >= TARGET_SPEEDUP else "NOT met"),
    )
    console.print(table)
    if r.write_seconds:
        console.print(f"(writing the synthetic runs took {r.write_seconds:.1f} s, not counted)")
