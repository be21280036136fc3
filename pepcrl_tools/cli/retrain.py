"""``pepcrl-tools retrain RUN... --out DIR [--replay]``: learners rebuilt from logs alone.

Without ``--replay``: G is rebuilt from the logged episodes of every RUN (any algorithm;
heuristic runs too), streamed through the reader with G bounded by its capacity. The
offline PN trainer fits the PN on the (experience, agent parameters, Δr) triples of the
training runs among the inputs (their update schedule replayed) and reports held-out MSE
beside the mean-Δr predictor's; then N DQN agents train on the logged transitions with
PN-prioritized (``--sampling pn``, annealing + IS as online) or uniform sampling. That
training is recorded in DIR like an online run (``/learner/update``,
``/learner/checkpoint``; ``checkpoints/epoch_K/``), so ``record --checkpoint DIR`` runs it.

With ``--replay``: RUN's online update schedule is re-executed from its logs and every
logged checkpoint hash checked; the first divergence is named (epoch, agent, tensor).
Exit code 0 when everything was reproduced, 1 on a divergence or missing episodes, 2 on
bad input.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from pepcrl_tools.cli.common import UserError, cli_errors, console, err_console

Sampling = Literal["pn", "uniform"]


def _progress() -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("episodes {task.fields[episodes]}  updates {task.fields[updates]}"),
        TimeElapsedColumn(),
        console=err_console,
        transient=False,
    )


def _warn_skipped(lines: list[str]) -> None:
    for line in lines:
        err_console.print(f"[yellow]warning:[/] skipped: {line}", highlight=False, soft_wrap=True)


def _run_replay(run: Path, out: Path | None) -> int:
    import torch

    from pepcrl_tools.offline.logs import OfflineInputError
    from pepcrl_tools.offline.replay import replay_run

    torch.set_num_threads(1)
    if out is not None and out.exists() and any(out.iterdir()):
        raise UserError(f"{out}: exists and is not empty; pick a new folder")
    with _progress() as bar:
        task = bar.add_task(f"replay {run.name}", total=None, episodes=0, updates=0)
        counts = {"episodes": 0, "updates": 0}

        def on_episode(_ref: Any) -> None:
            counts["episodes"] += 1
            bar.update(task, episodes=counts["episodes"])

        def on_epoch(ep: Any) -> None:
            counts["updates"] += int(ep.update is not None)
            bar.update(task, updates=counts["updates"], advance=1)

        try:
            report = replay_run(run, out_dir=out, on_episode=on_episode, on_epoch=on_epoch)
        except OfflineInputError as exc:
            raise UserError(str(exc)) from None
    _warn_skipped(report.skipped)
    epochs = report.epochs_replayed
    span = f"epochs {epochs[0]}..{epochs[-1]}" if epochs else "no epoch"
    if out is not None:
        (out / "replay.json").write_text(json.dumps(_report_dict(report), indent=2))
    if report.divergence is not None:
        console.print(f"[bold red]diverged[/] at {report.divergence.describe()}", highlight=False)
        ck = report.checkpoint_divergence
        if ck is not None and ck is not report.divergence:
            console.print(f"first differing checkpoint: {ck.describe()}", highlight=False)
        console.print(
            f"before it: {report.checkpoint_files_checked} checkpoint files and "
            f"{report.updates_checked} update records matched ({span} replayed)",
            highlight=False,
        )
        return 1
    if report.stopped is not None:
        console.print(
            f"[yellow]incomplete:[/] {report.stopped}; {span} replayed, "
            f"{report.checkpoint_files_checked} checkpoint files reproduced", highlight=False,
        )  # fmt: skip
        return 1
    console.print(
        f"[bold green]reproduced[/] {report.checkpoint_files_checked} checkpoint files bit for bit "
        f"({span}; {report.updates_checked} update records, {report.pn_checked} PN updates equal)",
        highlight=False,
    )
    return 0


def _report_dict(report: Any) -> dict[str, Any]:
    def div(d: Any) -> Any:
        return None if d is None else {**vars(d), "text": d.describe()}

    return {
        "run": str(report.run),
        "reproduced": report.reproduced,
        "epochs_replayed": report.epochs_replayed,
        "updates_checked": report.updates_checked,
        "pn_checked": report.pn_checked,
        "checkpoint_files_checked": report.checkpoint_files_checked,
        "divergence": div(report.divergence),
        "checkpoint_divergence": div(report.checkpoint_divergence),
        "stopped": report.stopped,
        "skipped": report.skipped,
    }


@cli_errors
def retrain(
    runs: Annotated[
        list[Path],
        typer.Argument(metavar="RUN...", help="Run folders (or .mcap files) to learn from."),
    ],
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for the retrained learner (new or empty).")
    ] = None,
    replay: Annotated[
        bool, typer.Option("--replay", help="Re-execute RUN's logged update schedule and check it.")
    ] = False,
    sampling: Annotated[
        str, typer.Option(help="pn: PN-prioritized with annealing and IS; uniform.")
    ] = "pn",
    capacity: Annotated[int, typer.Option(help="Capacity of G, in experiences.")] = 120,
    episodes_per_update: Annotated[
        int, typer.Option(help="Logged episodes added to G between two Algorithm 1 updates.")
    ] = 2,
    passes: Annotated[int, typer.Option(help="Passes over the logs.")] = 1,
    gradient_steps: Annotated[
        int | None, typer.Option(help="Gradient steps per update (default: the run's).")
    ] = None,
    checkpoint_every: Annotated[int, typer.Option(help="Checkpoint every K updates.")] = 10,
    kind: Annotated[
        list[str] | None,
        typer.Option(help="Episode kinds to learn from (train, test, eval; default all)."),
    ] = None,
    pn_epochs: Annotated[int, typer.Option(help="Passes of the offline PN trainer.")] = 50,
    seed: Annotated[int, typer.Option(help="Seed of the offline learner.")] = 0,
) -> None:
    """Rebuild G from logs and train the PN and N DQN agents offline, or --replay a run."""
    if not runs:
        raise UserError("give at least one RUN")
    for r in runs:
        if not r.exists():
            raise UserError(f"{r}: no such run")
    if replay:
        if len(runs) != 1:
            raise UserError("--replay takes exactly one RUN")
        code = _run_replay(runs[0], out)
        if code:
            raise typer.Exit(code=code)
        return
    if out is None:
        raise UserError("--out DIR is required (where the retrained learner goes)")
    if sampling not in ("pn", "uniform"):
        raise UserError(f"--sampling must be pn or uniform, not {sampling!r}")
    raise UserError("offline training (retrain without --replay) is not built yet")
