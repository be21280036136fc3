"""What ``report DIR`` adds for a sweep folder: the cells of its manifest that are not
finished, so a table over a sweep in progress says which of its rows are missing."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from pepcrl_tools.sweep.driver import MANIFEST, status


def missing_cells(paths: Sequence[Path], *, paper: bool = False) -> list[str]:
    """One line per unfinished cell of every sweep folder among ``paths`` (empty when
    none is a sweep folder), with the paper's AR and SR for that cell when ``paper``."""
    lines = []
    figures = _paper_figures() if paper else {}
    for path in paths:
        if not (Path(path) / MANIFEST).is_file():
            continue
        for row in status(Path(path)):
            if row.status == "finished":
                continue
            c = row.cell
            what = row.status + (f", {row.detail}" if row.detail else "")
            line = f"{c.map_name} {c.scenario} {c.algo} {c.capture} seed {c.seed}: {what}"
            got = figures.get((c.map_name, c.scenario, c.algo))
            if got:
                line += " (paper: " + ", ".join(f"{k} {v:g}" for k, v in sorted(got.items())) + ")"
            lines.append(line)
    return lines


def _paper_figures() -> dict[tuple[str, str, str], dict[str, float]]:
    """(our map, scenario, our algorithm) -> {metric: the paper's value} for AR and SR."""
    from analysis.paper import ALGO_TO_PAPER, MAP_TO_PAPER, paper_table

    maps = {v: k for k, v in MAP_TO_PAPER.items()}
    algos: dict[str, str] = {}
    for ours, theirs in ALGO_TO_PAPER.items():
        algos.setdefault(theirs, ours)
    out: dict[tuple[str, str, str], dict[str, float]] = {}
    for m, sc, metric, algo, value in paper_table().collect().iter_rows():
        if metric in ("AR", "SR") and m in maps and algo in algos and value is not None:
            out.setdefault((maps[m], sc, algos[algo]), {})[metric] = float(value)
    return out
