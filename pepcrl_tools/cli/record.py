"""``pepcrl-tools record``: run a policy on a map and record every episode to MCAP."""

from __future__ import annotations

import functools
import hashlib
import platform
import signal
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from pepcrl_tools.cli.common import UserError, cli_errors, console
from pepcrl_tools.sim.config import CaptureRule, Detail, Scenario, SimConfig

HEURISTIC_ALGOS = ("random", "greedy")
LEARNING_ALGOS = ("pepcrl", "a-mvp", "b-mvp")
BASELINE_ALGOS = ("dqn", "ddpg", "maddpg", "td3-dmap", "ppo", "t3omvp")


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
    if algo in BASELINE_ALGOS:
        raise UserError(f"algorithm {algo!r} is a paper baseline that is not implemented yet")
    known = ", ".join(HEURISTIC_ALGOS + LEARNING_ALGOS)
    raise UserError(f"unknown algorithm {algo!r}; known: {known}")


def base_manifest(
    *,
    algo: str,
    map_name: str,
    net_path: Path,
    scenario: Scenario,
    sim: SimConfig,
    n_background: int,
    seed: int,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    from pepcrl_tools.runner import git_revision, package_versions

    m: dict[str, Any] = {
        "algo": algo,
        "map_name": map_name,
        "net_file": net_path.name,
        "map_sha256": hashlib.sha256(net_path.read_bytes()).hexdigest(),
        "scenario": scenario.name,
        "n_pursuers": scenario.n_pursuers,
        "n_evaders": scenario.n_evaders,
        "n_background": n_background,
        "seed": seed,
        "sim_config": sim.to_dict(),
        "versions": {**package_versions(), "python": platform.python_version()},
        "git_revision": git_revision(Path(__file__).resolve().parent),
        "command": sys.argv[1:],
    }
    m.update(extra or {})
    return m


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
    algo: Annotated[str, typer.Option(help="random, greedy, pepcrl, a-mvp or b-mvp.")] = "greedy",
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
) -> None:
    """Run episodes and record them to a run folder of MCAP files."""
    from pepcrl_tools.sim.network import RoadNetwork
    from pepcrl_tools.sim.world import PursuitWorld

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
    # validates corners, start slots and the background count before anything is written
    PursuitWorld(network, sc, sim, n_background=n_bg)

    if algo in LEARNING_ALGOS and checkpoint is None:
        from pepcrl_tools.cli.train_cmd import record_training

        record_training(
            out=out,
            algo=algo,
            network=network,
            map_name=name,
            net_path=net_path,
            scenario=sc,
            sim=sim,
            n_background=n_bg,
            seed=seed,
            epochs=epochs or 1,
            resume=resume,
            progress=_progress(),
            episodes_per_epoch=episodes_per_epoch,
            max_cap=max_cap,
            updates_per_epoch=updates_per_epoch,
            test_episodes=test_episodes,
        )
        return
    if resume:
        raise UserError("--resume applies to training runs (--algo pepcrl|a-mvp|b-mvp --epochs E)")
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
        out=out,
        factory=factory,
        algo=algo_label,
        network=network,
        map_name=name,
        net_path=net_path,
        scenario=sc,
        sim=sim,
        n_background=n_bg,
        seed=seed,
        episodes=n_episodes,
        workers=workers,
        manifest_extra={"checkpoint": str(checkpoint) if checkpoint else None},
    )


def record_episodes(
    *,
    out: Path,
    factory: Any,
    algo: str,
    network: Any,
    map_name: str,
    net_path: Path,
    scenario: Scenario,
    sim: SimConfig,
    n_background: int,
    seed: int,
    episodes: int,
    workers: int,
    manifest_extra: dict[str, Any] | None = None,
    kind: str = "eval",
) -> Path:
    """Record ``episodes`` evaluation episodes of a policy into a new run folder."""
    from pepcrl_tools.runner import WorldSpec, episode_seed, run_episode, run_parallel, write_result
    from pepcrl_tools.sim.world import PursuitWorld
    from recorders import RunWriter

    manifest = base_manifest(
        algo=algo,
        map_name=map_name,
        net_path=net_path,
        scenario=scenario,
        sim=sim,
        n_background=n_background,
        seed=seed,
        extra={"episodes": episodes, "workers": workers, "kind": kind, **(manifest_extra or {})},
    )
    jobs = [(k, episode_seed(seed, k)) for k in range(episodes)]

    def meta(k: int, s: int) -> dict[str, Any]:
        return {
            "run_id": out.name,
            "episode_id": k,
            "seed": s,
            "map_name": map_name,
            "map_sha256": network.sha256,
            "scenario": scenario,
            "algo": algo,
            "kind": kind,
            "epoch": -1,
            "sim_config": sim,
        }

    successes = 0
    with RunWriter(out, manifest=manifest, net_xml=net_path) as writer, _progress() as progress:
        _install_sigterm()
        task = progress.add_task(f"{algo} {map_name} {scenario.name}", total=episodes, status="")
        if workers > 1:
            spec = WorldSpec(
                net_path=str(net_path),
                scenario=scenario,
                sim=sim,
                n_background=n_background,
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
            world = PursuitWorld(network, scenario, sim, n_background=n_background)
            policy = factory(network, scenario)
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
