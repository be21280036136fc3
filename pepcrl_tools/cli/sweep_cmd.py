"""``pepcrl-tools sweep``: run a grid of experiment cells (training + evaluation) from a
TOML spec into one folder, on local processes or Ray; resume it, extend it, or show
where it stands."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from pepcrl_tools.cli.common import LineProgress, UserError, cli_errors, console, err_console

if TYPE_CHECKING:
    from pepcrl_tools.sweep.cell import CellResult
    from pepcrl_tools.sweep.spec import Cell


@cli_errors
def sweep(
    target: Annotated[
        Path,
        typer.Argument(
            help="The spec (a .toml file), or with --status a sweep folder.", exists=True
        ),
    ],
    out: Annotated[
        Path | None, typer.Option("--out", help="The sweep folder (created, resumed or extended).")
    ] = None,
    workers: Annotated[
        int, typer.Option(min=1, help="Cells at a time: local processes, or a local Ray's CPUs.")
    ] = 1,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            metavar="auto|ADDRESS",
            help="Run cells as Ray tasks: 'auto' starts a Ray for this command (or joins "
            "$RAY_ADDRESS), ADDRESS joins a cluster. Needs pip install '.[ray]'.",
        ),
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="List the cells and their estimated cost; run none.")
    ] = False,
    status: Annotated[
        bool, typer.Option("--status", help="Show finished, running, failed and pending cells.")
    ] = False,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help='Override a spec key (train.epochs=2, grid.algorithms=["dqn"]) or pass '
            "SECTION.FIELD=VALUE to every training run's record --set (repeatable).",
        ),
    ] = None,
    attempts: Annotated[
        int, typer.Option(min=1, help="Child processes a cell may start before it fails.")
    ] = 3,
) -> None:
    """Run every cell of a spec (map x scenario x algorithm x seed x capture rule: a
    training run and the evaluation of its last checkpoint) into one folder. Running it
    again skips finished cells and resumes interrupted ones."""
    from pepcrl_tools.sweep import driver

    if status:
        folder = out or target
        if not folder.is_dir():
            raise UserError(f"{folder}: --status takes a sweep folder")
        _print_status(folder, driver.status(folder))
        return
    if target.is_dir():
        raise UserError(f"{target}: a folder; give the spec file (or --status to show a sweep)")
    if out is None:
        raise UserError("--out DIR is needed: the sweep folder")
    from pepcrl_tools.runner import max_workers
    from pepcrl_tools.sweep.spec import load_spec

    limit = max_workers()
    if ray is None and workers > limit:
        raise UserError(
            f"--workers {workers}: expected 1 to {limit} (one libsumo process per core)"
        )
    spec = load_spec(target, set_)
    plan = driver.plan(spec, out)
    _check_trained_configs(plan.cells, out)
    if dry_run:
        _print_plan(plan, out, workers)
        return
    if not plan.todo:
        console.print(
            f"nothing to do: all {len(plan.cells)} cells of {target} are finished in {out}",
            highlight=False,
            soft_wrap=True,
        )
        return
    if plan.new and len(plan.new) < len(plan.cells):
        console.print(
            f"extending {out} with {len(plan.new)} new cells (the other "
            f"{len(plan.cells) - len(plan.new)} are kept as they are)",
            highlight=False,
            soft_wrap=True,
        )
    executor: Any
    startup = 0.0
    from contextlib import ExitStack

    from pepcrl_tools.sweep.cost import SweepClock
    from pepcrl_tools.sweep.executors import LocalExecutor, RayExecutor, RayOptions

    with ExitStack() as stack:
        if ray is not None:
            sweep_id = hashlib.sha256(str(out.resolve()).encode()).hexdigest()[:12]
            ex = RayExecutor(
                RayOptions(address=ray, workers=workers, attempts=attempts), sweep_id=sweep_id
            )
            executor = stack.enter_context(ex)
            startup = ex.startup_s
            where = f"Ray ({'started here' if ray == 'auto' else ray}, {startup:.1f} s to start)"
        else:
            executor = LocalExecutor(workers, attempts=attempts)
            where = f"{workers} local process{'es' if workers > 1 else ''}"
        console.print(
            f"sweep {target.name}: {len(plan.todo)} of {len(plan.cells)} cells to run on {where}",
            highlight=False,
            soft_wrap=True,
        )
        bar = stack.enter_context(_progress())
        task = bar.add_task("cells", total=len(plan.todo), status="", eta_s=None)
        failed = 0
        # the ETA of a proportion of cells done misleads (a T3OMVP cell is 20 of the
        # others): it comes from the cost model, at the pace of the finished cells
        clock = SweepClock(plan.todo, workers)

        def on_start(cell: Cell) -> None:
            clock.start(cell.id, time.monotonic())

        def on_done(cell: Cell, result: CellResult | None, error: str | None) -> None:
            nonlocal failed
            if result is None:
                failed += 1
                err_console.print(f"[red]failed:[/] {error}", highlight=False, soft_wrap=True)
            else:
                console.print(
                    f"finished {cell.id}: train {result.train_s:.0f} s, eval "
                    f"{result.eval_s:.0f} s, {result.episodes} episodes, "
                    f"{result.attempts} process{'es' if result.attempts != 1 else ''}",
                    highlight=False,
                    soft_wrap=True,
                )
            now = time.monotonic()
            clock.finish(cell.id, now)
            left = clock.left(now)
            status = f"{failed} failed, " if failed else ""
            bar.update(task, advance=1, eta_s=left,
                       status=f"{status}pace {clock.pace:.2f}x the cost model")  # fmt: skip

        outcome = driver.run_sweep(spec, out, executor, spec_file=str(target), on_done=on_done,
                                   on_start=on_start)  # fmt: skip
    rate = outcome.episodes / outcome.wall_s if outcome.wall_s > 0 else 0.0
    extra = f" (Ray start-up {startup:.1f} s not counted)" if ray is not None else ""
    console.print(
        f"{len(outcome.finished)} cells finished, {len(outcome.failed)} failed: "
        f"{outcome.episodes} episodes in {outcome.wall_s:.1f} s, {rate:.3f} episodes/s{extra}",
        highlight=False,
        soft_wrap=True,
    )
    if outcome.failed:
        raise typer.Exit(code=1)


def _progress() -> Any:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    if not console.is_terminal:
        return LineProgress(console)
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        console=console,
    )


def _check_trained_configs(cells: list[Cell], out: Path) -> None:
    """One line of error where a cell's training run in DIR holds other training configs
    than its command resolves to today (record's defaults changed since it ran):
    skipping it, or resuming it under its own configs, would mix two settings in one
    table. Cells whose manifest does not read are left to their own resume's errors."""
    from pepcrl_tools.recording.configs import (
        command_configs,
        config_differences,
        stored_configs,
    )
    from pepcrl_tools.sweep.cell import train_dir
    from recorders.reader import read_manifest

    for cell in cells:
        path = train_dir(out, cell) / "manifest.json"
        if cell.train_args is None or not path.is_file():
            continue
        manifest, problems = read_manifest(path)
        if problems:
            continue
        diff = config_differences(stored_configs(manifest, str(path)),
                                  command_configs(cell.train_args))  # fmt: skip
        if diff:
            more = "" if len(diff) == 1 else f", and {len(diff) - 1} more"
            raise UserError(
                f"{out}: cell {cell.id} was trained with other settings than its command "
                f"gives today ({diff[0]}{more}); record's defaults changed since: use a new --out"
            )


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _print_plan(plan: Any, out: Path, workers: int) -> None:
    from rich.table import Table

    from pepcrl_tools.sweep.cell import eval_dir
    from pepcrl_tools.sweep.cost import estimate, longest_first, makespan
    from pepcrl_tools.sweep.driver import read_state

    table = Table(title=f"cells of the sweep into {out}")
    for col in ("cell", "state", "episodes", "steps (max)", "grad steps", "estimate", "took"):
        table.add_column(
            col, justify="left" if col in ("cell", "state") else "right", overflow="fold"
        )
    total = 0.0
    todo = {c.id for c in plan.todo}
    new = {c.id for c in plan.new}
    episodes = 0
    took_s = estimated_s = 0.0
    for cell in plan.cells:
        cost = estimate(cell)
        finished = eval_dir(out, cell).is_dir()
        state = "finished" if finished else ("new" if cell.id in new else "to run")
        if cell.id in todo:
            total += cost.seconds
            episodes += cost.episodes
        took = ""
        result = read_state(out, cell).get("result") if finished else None
        if result:
            secs = float(result.get("train_s", 0)) + float(result.get("eval_s", 0))
            took, took_s, estimated_s = _clock(secs), took_s + secs, estimated_s + cost.seconds
        table.add_row(
            cell.id, state, str(cost.episodes), f"{cost.steps:,}", f"{cost.grad_steps:,}",
            _clock(cost.seconds), took,
        )  # fmt: skip
    console.print(table)
    # the wall time of the order the sweep runs them in (longest first), on K workers
    todo_s = [estimate(c).seconds for c in longest_first(plan.todo)]
    k = f"{workers} worker{'s' if workers != 1 else ''}"
    console.print(
        f"{len(plan.todo)} of {len(plan.cells)} cells to run: {episodes} episodes, about "
        f"{_clock(total)} of CPU time ({_clock(makespan(todo_s, workers))} on {k}, longest "
        "first) at the rates of pepcrl_tools/sweep/cost.py",
        highlight=False,
        soft_wrap=True,
    )
    if estimated_s > 0:
        ratio = took_s / estimated_s
        console.print(
            f"the finished cells took {ratio:.2f}x their estimate here: the cells to run "
            f"would take about {_clock(total * ratio)} "
            f"({_clock(makespan([s * ratio for s in todo_s], workers))} on {k}) at that pace",
            highlight=False,
            soft_wrap=True,
        )


def _print_status(out: Path, rows: list[Any]) -> None:
    from collections import Counter

    from rich.table import Table

    table = Table(title=f"sweep {out}")
    for col in ("cell", "status", "detail"):
        table.add_column(col, overflow="fold")
    style = {"finished": "green", "running": "cyan", "failed": "red", "pending": ""}
    for r in rows:
        shown = f"[{style[r.status]}]{r.status}[/]" if style[r.status] else r.status
        table.add_row(r.cell.id, shown, r.detail)
    console.print(table)
    counts = Counter(r.status for r in rows)
    console.print(
        ", ".join(f"{counts.get(s, 0)} {s}" for s in ("finished", "running", "failed", "pending")),
        highlight=False,
    )
