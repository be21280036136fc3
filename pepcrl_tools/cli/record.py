"""``pepcrl-tools record``: run a policy on a map and record every episode to MCAP.

This module parses the options and calls down: the run's set-up is
:func:`pepcrl_tools.recording.setup.build_setup`, training is
:func:`pepcrl_tools.recording.training.record_training`, a checkpoint's policy is
:mod:`pepcrl_tools.recording.checkpoints`. Evaluation episodes are recorded here
(:func:`record_episodes`), with the progress bar.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from pepcrl_tools.agents.registry import BASELINES
from pepcrl_tools.cli.common import LineProgress, UserError, cli_errors, console, err_console
from pepcrl_tools.recording.setup import RecordSetup, build_setup
from pepcrl_tools.sim.config import CaptureRule, Detail
from pepcrl_tools.sim.sumo_log import WARNINGS_DIR, drop_empty_folder

HEURISTIC_ALGOS = ("random", "greedy")
BASELINE_ALGOS = tuple(BASELINES)
LEARNING_ALGOS = ("pepcrl", "a-mvp", "b-mvp", *BASELINE_ALGOS)


class _Headed:
    """A progress display that prints a few header lines when it starts: after the run
    folder is open, so bad input still fails in one line."""

    def __init__(self, inner: Any, header: list[str]) -> None:
        self._inner = inner
        self._header = header

    def __enter__(self) -> Any:
        for line in self._header:
            console.print(line, highlight=False)
        self._inner.__enter__()
        return self

    def __exit__(self, *exc: Any) -> Any:
        return self._inner.__exit__(*exc)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def _progress(header: list[str] | None = None) -> Any:
    """A live bar with elapsed time and ETA on a terminal; elsewhere (a log file, CI) a
    plain line now and then (:class:`LineProgress`), since a bar shows only at the end."""
    return _Headed(_bar(), header or [])


def _bar() -> Any:
    if not console.is_terminal:
        return LineProgress(console)
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=False,
    )


def check_algo(algo: str) -> str:
    algo = algo.lower()
    if algo in HEURISTIC_ALGOS or algo in LEARNING_ALGOS:
        return algo
    known = ", ".join(HEURISTIC_ALGOS + LEARNING_ALGOS)
    raise UserError(f"unknown algorithm {algo!r}; known: {known}")


def check_workers(workers: int) -> int:
    """``--workers`` between 1 and the machine's cores (:func:`runner.max_workers`)."""
    from pepcrl_tools.runner import max_workers

    limit = max_workers()
    if not 1 <= workers <= limit:
        raise UserError(
            f"--workers {workers}: expected 1 to {limit} (one libsumo process per CPU core)"
        )
    return workers


@cli_errors
def record(
    out: Annotated[Path, typer.Option("--out", help="Run folder to create (must not hold a run).")],
    map_name: Annotated[
        str, typer.Option("--map", help="A standard map name (see `maps list`).")
    ] = "grid3x3",
    net: Annotated[
        Path | None, typer.Option("--net", help="Any SUMO .net.xml instead of a standard map.")
    ] = None,
    scenario: Annotated[str, typer.Option(help="P{N}-E{M} with N > M >= 1.")] = "P6-E3",
    algo: Annotated[
        str,
        typer.Option(
            help="random, greedy, pepcrl, a-mvp, b-mvp, or a baseline: dqn, ddpg, maddpg, "
            "td3-dmap, ppo, t3omvp."
        ),
    ] = "greedy",
    episodes: Annotated[
        int | None, typer.Option(min=1, help="Evaluation episodes to record.")
    ] = None,
    epochs: Annotated[
        int | None, typer.Option(min=1, help="Training epochs (learning algorithms).")
    ] = None,
    checkpoint: Annotated[
        Path | None,
        typer.Option(help="Evaluate a checkpoint: RUN (its last epoch) or RUN/epoch-K."),
    ] = None,
    seed: Annotated[
        int, typer.Option(min=0, help="Run seed (>= 0); episode k uses a seed derived from it.")
    ] = 0,
    workers: Annotated[
        int, typer.Option(min=1, help="Local processes, one libsumo each (at most the CPU count).")
    ] = 1,
    capture: Annotated[str, typer.Option(help="Capture rule: swept (default) or point.")] = "swept",
    detail: Annotated[
        str,
        typer.Option(
            help="agents (the lane counts BV_t, no background positions), or full (also "
            "every background vehicle's position each step, for the view's traffic dots)."
        ),
    ] = "agents",
    background: Annotated[
        int | None,
        typer.Option(min=0, help="Background vehicles (default: the map's own count)."),
    ] = None,
    max_steps: Annotated[int, typer.Option(min=1, help="Step limit st (Table I: 800).")] = 800,
    pursuer_start: Annotated[
        str | None,
        typer.Option(help="Junction id where the pursuers start (default: the corner at min x+y)."),
    ] = None,
    evader_start: Annotated[
        str | None,
        typer.Option(help="Junction id where the evaders start (default: the corner at max x+y)."),
    ] = None,
    resume: Annotated[bool, typer.Option(help="Continue an interrupted training run.")] = False,
    episodes_per_epoch: Annotated[
        int, typer.Option(min=1, help="Training: Algorithm 2 episodes per epoch (they feed G).")
    ] = 2,
    max_cap: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="Training: capacity of G in entries (default 240 for every learner with "
            "replay; PPO's G is N x episodes/epoch whatever this says).",
        ),
    ] = None,
    updates_per_epoch: Annotated[
        int, typer.Option(min=1, help="Training: gradient steps per agent per Algorithm 1 call.")
    ] = 100,
    test_episodes: Annotated[
        int, typer.Option(min=0, help="Training: greedy test episodes after each epoch (not in G).")
    ] = 1,
    set_: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            help="Training: override a config field, SECTION.FIELD=VALUE with SECTION train, "
            "dqn, pn, cognition or (a baseline's own) algo (repeatable), e.g. --set dqn.lr=1e-3.",
        ),
    ] = None,
) -> None:
    """Run episodes and record them to a run folder of MCAP files."""
    algo = check_algo(algo)
    check_workers(workers)
    learning = algo in LEARNING_ALGOS and checkpoint is None
    if epochs is not None and not learning:
        why = "--checkpoint evaluates a trained run" if checkpoint else f"{algo} does not learn"
        raise UserError(f"--epochs trains a learning algorithm (pepcrl, a-mvp, b-mvp); {why}")
    if capture not in ("swept", "point"):
        raise UserError(f"capture rule {capture!r}: expected swept or point")
    if detail not in ("full", "agents"):
        raise UserError(f"detail {detail!r}: expected full or agents")
    cap_rule: CaptureRule = "point" if capture == "point" else "swept"
    det: Detail = "agents" if detail == "agents" else "full"
    setup = build_setup(
        scenario=scenario,
        seed=seed,
        map_name=map_name,
        net=net,
        capture=cap_rule,
        detail=det,
        background=background,
        max_steps=max_steps,
        pursuer_start=pursuer_start,
        evader_start=evader_start,
        warnings_dir=out / WARNINGS_DIR,
    )
    sc = setup.scenario
    starts = setup.make_world().starts  # checks starts, slots, background: nothing written yet

    if algo in LEARNING_ALGOS and checkpoint is None:
        from pepcrl_tools.recording.training import record_training

        record_training(
            setup,
            out=out,
            algo=algo,
            epochs=epochs or 1,
            resume=resume,
            progress=_progress(_setup_lines(setup, starts)),
            episodes_per_epoch=episodes_per_epoch,
            max_cap=max_cap,
            updates_per_epoch=updates_per_epoch,
            test_episodes=test_episodes,
            overrides=set_,
            workers=workers,
            say=console.print,
        )
        drop_empty_folder(out)
        return
    if resume:
        raise UserError("--resume applies to training runs (--algo pepcrl|a-mvp|b-mvp --epochs E)")
    if set_:
        raise UserError("--set applies to training runs (--algo pepcrl|a-mvp|b-mvp --epochs E)")
    extra: dict[str, Any] = {"checkpoint": None}
    if checkpoint is not None:
        from pepcrl_tools.recording.checkpoints import (
            checkpoint_info,
            checkpoint_policy_factory,
            resolve_checkpoint,
        )

        ckpt_set = resolve_checkpoint(checkpoint)  # reads the training log: once
        factory, algo_label = checkpoint_policy_factory(ckpt_set, sc)
        extra = checkpoint_info(checkpoint, ckpt_set)
    else:
        from pepcrl_tools.agents.heuristics import make_heuristic

        factory = functools.partial(make_heuristic, algo)
        algo_label = algo
    n_episodes = episodes if episodes is not None else 1
    if n_episodes < 1:
        raise UserError("--episodes must be >= 1")
    record_episodes(
        setup,
        out=out,
        factory=factory,
        algo=algo_label,
        episodes=n_episodes,
        workers=workers,
        manifest_extra=extra,
        header=_setup_lines(setup, starts),
    )
    drop_empty_folder(out)


def record_episodes(
    setup: RecordSetup,
    *,
    out: Path,
    factory: Any,
    algo: str,
    episodes: int,
    workers: int,
    manifest_extra: dict[str, Any] | None = None,
    kind: str = "eval",
    header: list[str] | None = None,
) -> Path:
    """Record ``episodes`` evaluation episodes of a policy into a new run folder."""
    from pepcrl_tools.runner import WorldSpec, episode_seed, run_episode, run_parallel, write_result
    from recorders import RunWriter

    sc = setup.scenario
    extra = {"episodes": episodes, "workers": workers, "kind": kind, **(manifest_extra or {})}
    manifest = setup.manifest(algo, extra)
    jobs = [(k, episode_seed(setup.seed, k)) for k in range(episodes)]

    def meta(k: int, s: int) -> dict[str, Any]:
        return setup.episode_meta(
            run_id=out.name, episode_id=k, seed=s, algo=algo, kind=kind, epoch=-1
        )

    successes = 0
    done = 0
    try:
        with (
            RunWriter(out, manifest=manifest, net_xml=setup.net_path) as writer,
            _progress(header) as progress,
        ):
            task = progress.add_task(
                f"{algo} {setup.map_name} {sc.name}", total=episodes, status=""
            )
            if workers > 1:
                spec = WorldSpec(
                    net_path=str(setup.net_path),
                    scenario=sc,
                    sim=setup.sim,
                    n_background=setup.n_background,
                    policy_factory=factory,
                    warnings_dir=str(setup.warnings_dir) if setup.warnings_dir else None,
                )
                for result in run_parallel(spec, jobs, workers):
                    ep = writer.begin_episode(meta(result.episode_id, result.seed))
                    write_result(ep, result)
                    ep.end(result.summary)
                    successes += result.summary.success
                    done += 1
                    progress.update(
                        task, advance=1, status=f"SR {successes / (result.episode_id + 1):.2f}"
                    )
            else:
                world = setup.make_world()
                policy = factory(setup.network, sc)
                try:
                    for k, s in jobs:
                        ep = writer.begin_episode(meta(k, s))
                        summary = run_episode(world, policy, s, sink=ep)
                        ep.end(summary)
                        successes += summary.success
                        done += 1
                        progress.update(task, advance=1, status=f"SR {successes / (k + 1):.2f}")
                finally:
                    world.close()
    except KeyboardInterrupt:
        kept = (
            f"{done} of {episodes} episodes finished and kept in {out}"
            if done
            else "before any episode finished; nothing was recorded"
        )
        err_console.print(f"stopped: {kept}", soft_wrap=True)
        raise
    console.print(f"recorded {episodes} episodes to {out} (SR {successes / episodes:.2f})")
    return out


def _setup_lines(setup: RecordSetup, starts: Any) -> list[str]:
    """Where the agents start (and how far a corner moved) and the background count."""
    import maps

    lines = []
    for role, j, corner, moved in (
        ("pursuers", starts.pursuer, starts.pursuer_corner, starts.pursuer_moved_m),
        ("evaders", starts.evader, starts.evader_corner, starts.evader_moved_m),
    ):
        where = (
            f"junction {j!r} (moved {moved:.0f} m from the corner {corner!r}, which is off "
            "the main component)"
            if corner != j
            else f"junction {j!r}"
        )
        lines.append(f"{role} start at {where}")
    if setup.background_rule == "density":
        lines.append(
            f"background: {setup.n_background} vehicles, the standard maps' density "
            f"({maps.BACKGROUND_PER_LANE_KM:g} per lane-km over "
            f"{maps.lane_km(setup.network):.1f} lane-km); --background N to change"
        )
    else:
        lines.append(f"background: {setup.n_background} vehicles")
    return lines
