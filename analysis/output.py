"""Render a metric table as a rich table, Markdown, CSV or Parquet.

CSV and Parquet hold the table exactly (full float precision, one row per group and
metric). The terminal table and Markdown show the same rows with every number
rounded to :data:`DECIMALS` decimals, so each printed figure equals the stored one
rounded the same way.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Literal

import polars as pl
from rich.table import Table

Format = Literal["table", "md", "csv", "parquet"]
DECIMALS = 4
COLUMNS = ("algo", "map_name", "scenario", "setting", "metric", "value", "ci_low", "ci_high", "n")
HEADERS = {
    "algo": "algo",
    "map_name": "map",
    "scenario": "scenario",
    "setting": "setting",
    "metric": "metric",
    "value": "ours",
    "ci_low": "95% CI low",
    "ci_high": "95% CI high",
    "n": "n",
    "paper": "paper",
}


def _cell(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{DECIMALS}f}"
    return str(value)


def _rows(table: pl.DataFrame) -> tuple[list[str], list[list[str]]]:
    cols = [c for c in (*COLUMNS, "paper") if c in table.columns]
    rows = [[_cell(v) for v in row] for row in table.select(cols).iter_rows()]
    return [HEADERS[c] for c in cols], rows


def to_rich(table: pl.DataFrame, title: str = "Table III metrics") -> Table:
    """The terminal table: the 95 % CI bounds share one column; cells fold, never elide."""
    headers, rows = _rows(table)
    lo, hi = headers.index(HEADERS["ci_low"]), headers.index(HEADERS["ci_high"])
    out = Table(title=title)
    shown = headers[:lo] + ["95% CI"] + headers[hi + 1 :]
    for h in shown:
        left = h in ("algo", "map", "scenario", "metric")
        out.add_column(h, justify="left" if left else "right", overflow="fold")
    for row in rows:
        out.add_row(*row[:lo], f"[{row[lo]}, {row[hi]}]", *row[hi + 1 :])
    return out


def to_markdown(table: pl.DataFrame) -> str:
    headers, rows = _rows(table)
    lines = ["| " + " | ".join(headers) + " |"]
    lines.append("|" + "|".join("---" if i < 4 else "---:" for i in range(len(headers))) + "|")
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def to_csv(table: pl.DataFrame) -> str:
    buf = io.StringIO()
    table.write_csv(buf, float_precision=None)
    return buf.getvalue()


def write(table: pl.DataFrame, fmt: Format, out_dir: Path) -> Path:
    """Write ``report.{md,csv,parquet}`` under ``out_dir``; returns the path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if fmt == "parquet":
        path = out_dir / "report.parquet"
        table.write_parquet(path)
    elif fmt == "csv":
        path = out_dir / "report.csv"
        path.write_text(to_csv(table))
    elif fmt == "md":
        path = out_dir / "report.md"
        path.write_text(to_markdown(table))
    else:
        raise ValueError(f"format {fmt!r} is not written to a file")
    return path
