"""``pepcrl-tools report``: the paper's Table III metrics (and plots) from recorded runs."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from pepcrl_tools.cli.common import UserError, cli_errors, console, err_console

if TYPE_CHECKING:
    from analysis.report import Report

FormatName = Literal["table", "md", "csv", "parquet"]
KindName = Literal["eval", "test", "train"]


@cli_errors
def report(
    runs: Annotated[
        list[Path],
        typer.Argument(help="Run folders, .mcap files, or folders of run folders.", exists=True),
    ],
    format: Annotated[
        str, typer.Option("--format", "-f", help="table (terminal), md, csv or parquet.")
    ] = "table",
    out: Annotated[
        Path | None,
        typer.Option(help="Write report.{md,csv,parquet} here (parquet needs it)."),
    ] = None,
    plots: Annotated[
        Path | None,
        typer.Option(help="Write PNG plots here: training curves, PN loss, case study, congestion"),
    ] = None,
    paper: Annotated[
        bool, typer.Option("--paper", help="Put the paper's Table III figures beside ours.")
    ] = False,
    kind: Annotated[
        str,
        typer.Option(help="Episodes to report: eval (default), test or train."),
    ] = "eval",
    episode: Annotated[
        str | None,
        typer.Option(help="Case-study episode for --plots, as RUN_ID:EPISODE_ID or EPISODE_ID."),
    ] = None,
    congestion_episodes: Annotated[
        int, typer.Option(help="Episodes per algorithm for the congestion statistic.", min=1)
    ] = 20,
    cache: Annotated[
        Path | None,
        typer.Option(help="Parquet cache folder (default $PEPCRL_CACHE or ~/.cache/pepcrl-tools)."),
    ] = None,
    no_cache: Annotated[bool, typer.Option("--no-cache", help="Read every log afresh.")] = False,
    paired: Annotated[
        str | None,
        typer.Option(
            metavar="RUN",
            help="Compare every run with this one (its folder name) over the episode seeds "
            "they share: paired differences of AR, ATS and SR with 95 % t intervals.",
        ),
    ] = None,
    learning: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Training runs: AR and SR of the first and last K epochs' test episodes "
            "(--kind test unless given) instead of Table III.",
        ),
    ] = None,
) -> None:
    """Table III metrics (AR, SDR, ATS, SDTS, SR with 95 % CIs and episode counts) by
    algorithm x map x scenario, from the runs' evaluation episodes."""
    from analysis import output
    from analysis import report as rep

    if format not in ("table", "md", "csv", "parquet"):
        raise UserError(f"--format {format!r}: expected table, md, csv or parquet")
    if kind not in ("eval", "test", "train"):
        raise UserError(f"--kind {kind!r}: expected eval, test or train")
    if learning is not None and kind == "eval":
        kind = "test"
    if format == "parquet" and out is None:
        raise UserError("--format parquet writes a file: give --out DIR")
    with Progress(
        TextColumn("reading logs"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    ) as bar:
        task = bar.add_task("read", total=None)
        try:
            result = rep.build(
                runs,
                kind=kind,  # type: ignore[arg-type]
                paper=paper,
                cache_dir=cache,
                use_cache=not no_cache,
                learning=learning,
                on_file=lambda done, total: bar.update(task, completed=done, total=total),
            )
        except rep.NoEpisodes as exc:
            raise UserError(str(exc)) from None
    for problem in result.loaded.problems:
        err_console.print(
            f"[yellow]warning:[/] {problem}", highlight=False, markup=True, soft_wrap=True
        )
    if paired is not None:
        _print_paired(result, paired, format)
        return
    for warning in result.warnings:
        err_console.print(
            f"[yellow]warning:[/] {warning}", highlight=False, markup=True, soft_wrap=True
        )
    table = result.table
    for note in result.notes:  # what tells the rows apart (map contents, settings)
        err_console.print(f"note: {note}", highlight=False, soft_wrap=True)
    table_notes = len(result.notes)
    if format == "table":
        title = (
            f"first and last {learning} epochs ({kind} episodes)"
            if learning is not None
            else f"Table III metrics ({kind} episodes)"
        )
        console.print(output.to_rich(table, title=title))
        if out is not None:
            for fmt in ("md", "csv", "parquet"):
                output.write(table, fmt, out)  # type: ignore[arg-type]
            console.print(f"wrote report.md, report.csv, report.parquet to {out}")
    elif out is not None:
        path = output.write(table, format, out)  # type: ignore[arg-type]
        console.print(f"wrote {path}")
    elif format == "md":
        console.print(
            output.to_markdown(table), markup=False, highlight=False, soft_wrap=True, end=""
        )
    else:
        console.print(output.to_csv(table), markup=False, highlight=False, soft_wrap=True, end="")
    _mark_missing_cells(runs, paper)
    if plots is not None:
        try:
            written = rep.write_plots(
                result, plots, episode=episode, congestion_episodes=congestion_episodes
            )
        except rep.NoEpisodes as exc:
            raise UserError(str(exc)) from None
        for note in result.notes[table_notes:]:
            err_console.print(f"note: {note}", highlight=False, soft_wrap=True)
        for path in written:
            console.print(f"wrote {path}", highlight=False)


def _mark_missing_cells(runs: list[Path], paper: bool) -> None:
    """A sweep folder's cells that are not finished, one line each (sweep's hook)."""
    from pepcrl_tools.sweep.report import missing_cells

    for line in missing_cells(runs, paper=paper):
        err_console.print(f"missing cell: {line}", highlight=False, soft_wrap=True)


def _print_paired(result: Report, reference: str, format: str) -> None:
    import polars as pl
    from rich.markup import escape
    from rich.table import Table

    from analysis.paired import paired_table

    episodes = result.loaded.episodes.filter(pl.col("kind") == result.kind).collect()
    try:
        table = paired_table(episodes, reference)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if format == "csv":
        console.print(table.write_csv(), markup=False, highlight=False, soft_wrap=True, end="")
        return
    out = Table(title=f"paired differences over shared episode seeds ({result.kind} episodes)")
    for col in ("run", "vs", "metric", "mean", "95% CI", "pairs"):
        out.add_column(
            col, justify="left" if col in ("run", "vs", "metric") else "right", overflow="fold"
        )
    for r in table.iter_rows(named=True):
        out.add_row(
            escape(r["run"]),  # "algo [run]": brackets are not rich markup here
            escape(r["vs"]),
            r["metric"],
            f"{r['mean']:+.3f}",
            f"[{r['ci_low']:+.3f}, {r['ci_high']:+.3f}]",
            str(r["pairs"]),
        )
    console.print(out)


__all__ = ["report"]
_ = typer
