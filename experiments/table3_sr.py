"""Table III's SR in one small table: `report DIR --paper` pivoted to algorithm x scenario.

Each cell reads "point [95 % CI] (paper) / swept": SR under the authors' point capture
with its interval and the paper's figure, then SR under our swept rule; "-" where the
sweep has no finished evaluation. A row is an algorithm, a column a map's scenario.

    .venv/bin/python experiments/table3_sr.py runs/table3 [MAP]
"""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import polars as pl


def main() -> None:
    run = sys.argv[1]
    only_map = sys.argv[2] if len(sys.argv) > 2 else None
    csv = subprocess.run(
        [
            str(Path(sys.executable).with_name("pepcrl-tools")),
            "report",
            run,
            "--paper",
            "--format",
            "csv",
        ],  # fmt: skip
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    df = pl.read_csv(io.StringIO(csv)).filter(pl.col("metric") == "SR")
    if only_map is not None:
        df = df.filter(pl.col("map_name") == only_map)
    df = df.with_columns(
        pl.when(pl.col("setting").str.contains("point"))
        .then(pl.lit("point"))
        .otherwise(pl.lit("swept"))
        .alias("rule")
    )
    cols = sorted({(m, s) for m, s in df.select("map_name", "scenario").iter_rows()})
    algos = list(dict.fromkeys(df["algo"].to_list()))
    print("| algo | " + " | ".join(f"{m} {s}" for m, s in cols) + " |")
    print("|---|" + "---|" * len(cols))
    for a in algos:
        cells = []
        for m, s in cols:
            key = (pl.col("algo") == a) & (pl.col("map_name") == m) & (pl.col("scenario") == s)
            sub = df.filter(key)
            pt = sub.filter(pl.col("rule") == "point")
            sw = sub.filter(pl.col("rule") == "swept")
            if pt.is_empty() and sw.is_empty():
                cells.append("-")
                continue
            text = ""
            if not pt.is_empty():
                r = pt.row(0, named=True)
                paper = r.get("paper")
                text = f"{r['value']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]"
                text += f" ({paper:.2f})" if paper is not None else ""
            if not sw.is_empty():
                text += f" / {sw.row(0, named=True)['value']:.2f}"
            cells.append(text)
        print(f"| {a} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
