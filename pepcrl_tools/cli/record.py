"""``pepcrl-tools record``: run a policy on a map and record every episode to MCAP."""

from __future__ import annotations

import functools
import platform
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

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
from pepcrl_tools.sim.config import CaptureRule, Detail, Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.sumo_log import WARNINGS_DIR, drop_empty_folder

if TYPE_CHECKING:
    from pepcrl_tools.sim.world import PursuitWorld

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


def resolve_map(map_name: str | None, net: Path | None) -> tuple[Path, int | None, str]:
    import maps

    if net is not None:
        return maps.resolve(str(net))
    return maps.resolve(map_name or "grid3x3")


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


@dataclass(frozen=True, kw_only=True)
class RecordSetup:
    """What every recording of one ``record`` call shares: its world and its seed."""

    network: RoadNetwork
    """The parsed road network."""
    map_name: str
    """A standard map's name, or the file name of a user network."""
    net_path: Path
    """The .net.xml file (attached to every log file)."""
    scenario: Scenario
    """P{N}-E{M}."""
    sim: SimConfig
    """The world's rules."""
    n_background: int
    """Background vehicles kept on the map."""
    seed: int
    """The run seed; episode seeds derive from it."""
    warnings_dir: Path | None = None
    """Where the worlds keep SUMO's warnings (RUN/sumo-warnings); None: not kept."""
    background_rule: str = "given"
    """How n_background was chosen: 'given' (--background), 'map' (the recipe's count)
    or 'density' (a user network's default, per lane-km)."""

    def make_world(self) -> PursuitWorld:
        from pepcrl_tools.sim.world import PursuitWorld

        return PursuitWorld(
            self.network,
            self.scenario,
            self.sim,
            n_background=self.n_background,
            warnings_dir=self.warnings_dir,
        )

    def manifest(self, algo: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """The run folder's manifest: configs, seed, versions, map hash, git revision."""
        from pepcrl_tools.runner import git_revision, package_versions

        m: dict[str, Any] = {
            "algo": algo,
            "map_name": self.map_name,
            "net_file": self.net_path.name,
            "map_sha256": self.network.sha256,
            "scenario": self.scenario.name,
            "n_pursuers": self.scenario.n_pursuers,
            "n_evaders": self.scenario.n_evaders,
            "n_background": self.n_background,
            "background_rule": self.background_rule,
            "starts": self.network.start_junctions(
                self.sim.pursuer_start, self.sim.evader_start
            ).to_dict(),
            "seed": self.seed,
            "sim_config": self.sim.to_dict(),
            "versions": {**package_versions(), "python": platform.python_version()},
            "git_revision": git_revision(Path(__file__).resolve().parent),
            "command": sys.argv[1:],
        }
        m.update(extra or {})
        return m

    def episode_meta(self, **fields: Any) -> dict[str, Any]:
        """An episode's meta: this setup's map and scenario plus ``fields``."""
        return {
            "map_name": self.map_name,
            "map_sha256": self.network.sha256,
            "scenario": self.scenario,
            "sim_config": self.sim,
            **fields,
        }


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
        str, typer.Option(help="full, or agents (no background positions).")
    ] = "full",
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
            help="Training: capacity of G in entries (default 240 for pepcrl, a-mvp, b-mvp; "
            "N x episodes/epoch for the baselines).",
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
    sc = Scenario.parse(scenario)
    net_path, map_bg, name = resolve_map(map_name, net)
    network = RoadNetwork.from_file(net_path)
    import maps

    rule = "given" if background is not None else ("map" if map_bg is not None else "density")
    n_bg = background if background is not None else map_bg
    if n_bg is None:
        n_bg = maps.default_background(network)
    cap_rule: CaptureRule = "point" if capture == "point" else "swept"
    det: Detail = "agents" if detail == "agents" else "full"
    sim = SimConfig(
        capture_rule=cap_rule,
        detail=det,
        max_steps=max_steps,
        n_background=n_bg,
        pursuer_start=pursuer_start,
        evader_start=evader_start,
    )
    setup = RecordSetup(
        network=network,
        map_name=name,
        net_path=net_path,
        scenario=sc,
        sim=sim,
        n_background=n_bg,
        seed=seed,
        warnings_dir=out / WARNINGS_DIR,
        background_rule=rule,
    )
    starts = setup.make_world().starts  # checks starts, slots, background: nothing written yet

    if algo in LEARNING_ALGOS and checkpoint is None:
        from pepcrl_tools.cli.train_cmd import record_training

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
        )
        drop_empty_folder(out)
        return
    if resume:
        raise UserError("--resume applies to training runs (--algo pepcrl|a-mvp|b-mvp --epochs E)")
    if set_:
        raise UserError("--set applies to training runs (--algo pepcrl|a-mvp|b-mvp --epochs E)")
    if checkpoint is not None:
        from pepcrl_tools.cli.train_cmd import checkpoint_policy_factory

        factory, algo_label = checkpoint_policy_factory(checkpoint, sc)
    else:
        from pepcrl_tools.agents.heuristics import make_heuristic

        factory = functools.partial(make_heuristic, algo)
        algo_label = algo
    extra: dict[str, Any] = {"checkpoint": None}
    if checkpoint is not None:
        from pepcrl_tools.cli.train_cmd import checkpoint_info

        extra = checkpoint_info(checkpoint)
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
