"""``pepcrl-tools record``: run a policy on a map and record every episode to MCAP."""

from __future__ import annotations

import functools
import platform
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from pepcrl_tools.agents.registry import BASELINES
from pepcrl_tools.cli.common import UserError, cli_errors, console
from pepcrl_tools.sim.config import CaptureRule, Detail, Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork

if TYPE_CHECKING:
    from pepcrl_tools.sim.world import PursuitWorld

HEURISTIC_ALGOS = ("random", "greedy")
BASELINE_ALGOS = tuple(BASELINES)
LEARNING_ALGOS = ("pepcrl", "a-mvp", "b-mvp", *BASELINE_ALGOS)


def _progress() -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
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

    def make_world(self) -> PursuitWorld:
        from pepcrl_tools.sim.world import PursuitWorld

        return PursuitWorld(self.network, self.scenario, self.sim, n_background=self.n_background)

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
    episodes: Annotated[int | None, typer.Option(help="Evaluation episodes to record.")] = None,
    epochs: Annotated[
        int | None, typer.Option(help="Training epochs (learning algorithms).")
    ] = None,
    checkpoint: Annotated[
        Path | None, typer.Option(help="Evaluate a trained run's checkpoint: RUN or RUN/epoch-K.")
    ] = None,
    seed: Annotated[int, typer.Option(help="Run seed; episode k uses a seed derived from it.")] = 0,
    workers: Annotated[int, typer.Option(min=1, help="Local processes, one libsumo each.")] = 1,
    capture: Annotated[str, typer.Option(help="Capture rule: swept (default) or point.")] = "swept",
    detail: Annotated[
        str, typer.Option(help="full, or agents (no background positions).")
    ] = "full",
    background: Annotated[
        int | None, typer.Option(help="Background vehicles (default: the map's own count).")
    ] = None,
    max_steps: Annotated[int, typer.Option(help="Step limit st (Table I: 800).")] = 800,
    resume: Annotated[bool, typer.Option(help="Continue an interrupted training run.")] = False,
    episodes_per_epoch: Annotated[
        int, typer.Option(min=1, help="Training: Algorithm 2 episodes per epoch (they feed G).")
    ] = 2,
    max_cap: Annotated[
        int | None,
        typer.Option(help="Training: capacity of G in entries (default N x episodes/epoch)."),
    ] = None,
    updates_per_epoch: Annotated[
        int, typer.Option(min=1, help="Training: gradient steps per agent per Algorithm 1 call.")
    ] = 50,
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
    if capture not in ("swept", "point"):
        raise UserError(f"capture rule {capture!r}: expected swept or point")
    if detail not in ("full", "agents"):
        raise UserError(f"detail {detail!r}: expected full or agents")
    sc = Scenario.parse(scenario)
    net_path, map_bg, name = resolve_map(map_name, net)
    network = RoadNetwork.from_file(net_path)
    n_bg = background if background is not None else (map_bg if map_bg is not None else 0)
    cap_rule: CaptureRule = "point" if capture == "point" else "swept"
    det: Detail = "agents" if detail == "agents" else "full"
    sim = SimConfig(capture_rule=cap_rule, detail=det, max_steps=max_steps, n_background=n_bg)
    setup = RecordSetup(
        network=network,
        map_name=name,
        net_path=net_path,
        scenario=sc,
        sim=sim,
        n_background=n_bg,
        seed=seed,
    )
    setup.make_world()  # checks corners, start slots and the background count: nothing written yet

    if algo in LEARNING_ALGOS and checkpoint is None:
        from pepcrl_tools.cli.train_cmd import record_training

        record_training(
            setup,
            out=out,
            algo=algo,
            epochs=epochs or 1,
            resume=resume,
            progress=_progress(),
            episodes_per_epoch=episodes_per_epoch,
            max_cap=max_cap,
            updates_per_epoch=updates_per_epoch,
            test_episodes=test_episodes,
            overrides=set_,
        )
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
        manifest_extra={"checkpoint": str(checkpoint) if checkpoint else None},
    )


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
    with (
        RunWriter(out, manifest=manifest, net_xml=setup.net_path) as writer,
        _progress() as progress,
    ):
        _install_sigterm()
        task = progress.add_task(f"{algo} {setup.map_name} {sc.name}", total=episodes, status="")
        if workers > 1:
            spec = WorldSpec(
                net_path=str(setup.net_path),
                scenario=sc,
                sim=setup.sim,
                n_background=setup.n_background,
                policy_factory=factory,
            )
            for result in run_parallel(spec, jobs, workers):
                ep = writer.begin_episode(meta(result.episode_id, result.seed))
                write_result(ep, result)
                ep.end(result.summary)
                successes += result.summary.success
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
                    progress.update(task, advance=1, status=f"SR {successes / (k + 1):.2f}")
            finally:
                world.close()
    console.print(f"recorded {episodes} episodes to {out} (SR {successes / episodes:.2f})")
    return out


def _install_sigterm() -> None:
    """SIGTERM behaves like Ctrl-C: the writer closes its files cleanly."""

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread (e.g. under a test runner)
        pass
