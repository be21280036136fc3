"""SUMO's own warnings, kept beside a run: where they go and how many there are.

The world hands SUMO ``--error-log RUN/sumo-warnings/seed-S.log`` for the episode of
seed S (SUMO writes the file when it reloads or closes; empty ones are removed), so a
run folder keeps every warning SUMO printed: teleports, collisions, emergency braking,
routes it could not follow. ``inspect`` counts them with :func:`count_warnings`.
"""

from __future__ import annotations

from pathlib import Path

WARNINGS_DIR = "sumo-warnings"
"""Folder of a run that holds SUMO's warnings, one file per episode seed."""


def count_warnings(run_dir: str | Path) -> tuple[int, int]:
    """(warning lines, log files) under ``run_dir/sumo-warnings``; (0, 0) where none."""
    folder = Path(run_dir) / WARNINGS_DIR
    if not folder.is_dir():
        return 0, 0
    files = sorted(folder.glob("*.log"))
    lines = 0
    for path in files:
        with path.open(encoding="utf-8", errors="replace") as fh:
            lines += sum(1 for line in fh if line.startswith("Warning:"))
    return lines, len(files)


def drop_empty_folder(run_dir: str | Path) -> None:
    """Remove ``run_dir/sumo-warnings`` if it holds nothing: once every world of a run
    is done (the worlds themselves never remove it; several processes share it)."""
    folder = Path(run_dir) / WARNINGS_DIR
    try:
        folder.rmdir()
    except OSError:
        pass
