"""``bench retrain RUN...``: peak memory and time of ``retrain`` as the logs grow.

Each RUN is retrained on its own in a fresh process (``python -m pepcrl_tools.cli.main
retrain RUN --out TMP ...``); the process's peak resident set size comes from
``os.wait4`` (the kernel's ``ru_maxrss`` of that child alone). With G bounded by its
capacity and the logs streamed, peak RSS should not grow with the number of logged
episodes: the target is at most 1.5x the first RUN's peak.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from pepcrl_tools.cli.common import UserError, cli_errors, console

TARGET_RATIO = 1.5


@dataclass(frozen=True, kw_only=True)
class RetrainBench:
    run: Path
    episodes_read: int
    updates: int
    wall_seconds: float
    peak_rss_bytes: int
    buffer_peak_bytes: int
    exit_code: int


def measure(run: Path, args: Sequence[str], work_dir: Path) -> RetrainBench:
    """Retrain ``run`` in a child process; its wall time and peak RSS."""
    out = Path(tempfile.mkdtemp(prefix="retrain-", dir=work_dir)) / "out"
    cmd = [sys.executable, "-m", "pepcrl_tools.cli.main", "retrain", str(run), "--out", str(out),
           *args]  # fmt: skip
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert proc.stderr is not None
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        tail = err.decode(errors="replace").strip().splitlines()[-1:] or ["?"]
        raise UserError(f"retrain {run} failed (exit {proc.returncode}): {tail[0]}")
    summary = json.loads((out / "retrain.json").read_text())
    return RetrainBench(
        run=run, episodes_read=int(summary["episodes_read"]), updates=int(summary["updates"]),
        wall_seconds=wall, peak_rss_bytes=int(usage.ru_maxrss) * 1024,
        buffer_peak_bytes=int(summary["buffer_peak_bytes"]), exit_code=proc.returncode,
    )  # fmt: skip


def run(
    runs: Sequence[Path],
    *,
    capacity: int = 60,
    episodes_per_update: int = 10,
    gradient_steps: int = 5,
    sampling: str = "uniform",
    work_dir: Path | None = None,
) -> list[RetrainBench]:
    """Measure ``retrain`` on each run in turn (see the module docstring)."""
    args = ["--capacity", str(capacity), "--episodes-per-update", str(episodes_per_update),
            "--gradient-steps", str(gradient_steps), "--sampling", sampling,
            "--checkpoint-every", "0"]  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench-retrain-", dir=work_dir) as tmp:
        return [measure(Path(r), args, Path(tmp)) for r in runs]


@cli_errors
def bench_retrain(
    runs: Annotated[
        list[Path], typer.Argument(metavar="RUN...", help="Runs, each retrained alone.")
    ],
    capacity: Annotated[int, typer.Option(help="Capacity of G, in experiences.")] = 60,
    episodes_per_update: Annotated[int, typer.Option(help="Episodes between two updates.")] = 10,
    gradient_steps: Annotated[int, typer.Option(help="Gradient steps per update.")] = 5,
    sampling: Annotated[str, typer.Option(help="pn or uniform.")] = "uniform",
) -> None:
    """Peak RSS and time of `retrain` per RUN; the target is peak RSS within 1.5x of the first."""
    for path in runs:
        if not path.exists():
            raise UserError(f"{path}: no such run")
    rows = run(runs, capacity=capacity, episodes_per_update=episodes_per_update,
               gradient_steps=gradient_steps, sampling=sampling)  # fmt: skip
    table = Table(title=f"bench retrain (G capacity {capacity}, {sampling} sampling)")
    for col in ("run", "episodes", "updates", "wall s", "peak RSS MiB", "G peak MiB", "RSS ratio"):
        table.add_column(col, justify="right")
    base = rows[0].peak_rss_bytes
    for r in rows:
        table.add_row(
            str(r.run), str(r.episodes_read), str(r.updates), f"{r.wall_seconds:.1f}",
            f"{r.peak_rss_bytes / 2**20:.0f}", f"{r.buffer_peak_bytes / 2**20:.2f}",
            f"{r.peak_rss_bytes / base:.2f}",
        )  # fmt: skip
    console.print(table)
    worst = max(r.peak_rss_bytes for r in rows) / base
    verdict = "met" if worst <= TARGET_RATIO else "missed"
    console.print(f"largest peak RSS is {worst:.2f}x the first run's (target <= {TARGET_RATIO}x: "
                  f"{verdict})")  # fmt: skip
