"""``bench view``: how long turning one episode into a Rerun recording takes, against
how long the episode took to simulate.

Without ``--log`` it simulates one greedy episode itself (libsumo, in process),
records it to a temporary MCAP file, and times the view of that file. With ``--log``
it views an episode already recorded and takes the simulation time from the
episode's summary (``wall_time_s``). The target: the view costs under 10 % of the
simulation.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from pepcrl_tools.cli.common import UserError, cli_errors, console

TARGET_RATIO = 0.10


@dataclass(kw_only=True)
class ViewBench:
    map_name: str
    scenario: str
    algo: str
    steps: int
    n_background_seen: int
    sim_seconds: float
    """World stepping plus the policy, as measured here (or the summary's wall time)."""
    record_seconds: float
    """Writing the MCAP log (0 when the log was given)."""
    load_seconds: float
    """Reading the episode back through the reader."""
    log_seconds: float
    """Building and saving the Rerun recording."""
    rrd_bytes: int
    sim_source: str
    repeats: int = 1
    """How many times the view ran; the figures above are the median run."""
    first_view_seconds: float = 0.0
    """The first run's read + build, start-up costs included."""
    sim_cpu_seconds: float = 0.0
    """CPU time of world + policy (0 when taken from a log)."""
    view_cpu_seconds: float = 0.0
    """Median CPU time of a whole view run (all threads of this process)."""

    @property
    def view_seconds(self) -> float:
        return self.load_seconds + self.log_seconds

    @property
    def ratio(self) -> float:
        return self.view_seconds / self.sim_seconds if self.sim_seconds > 0 else float("inf")


def record_episode(
    out_file: Path,
    *,
    map_name: str = "grid3x3",
    scenario: str = "P8-E5",
    algo: str = "greedy",
    seed: int = 0,
    max_steps: int = 800,
    n_background: int | None = None,
    kind: str = "eval",
) -> tuple[float, float, int, float]:
    """Simulate one heuristic episode and write it to ``out_file``.

    Returns (wall seconds in world + policy, wall seconds in the writer, steps,
    CPU seconds in world + policy).
    """
    import maps
    from pepcrl_tools.agents.heuristics import make_heuristic
    from pepcrl_tools.sim.config import Scenario, SimConfig
    from pepcrl_tools.sim.network import RoadNetwork
    from pepcrl_tools.sim.world import PursuitWorld
    from recorders import LogWriter, map_sha256

    net_file, default_bg, name = maps.resolve(map_name)
    net_xml = Path(net_file).read_bytes()
    net = RoadNetwork.from_bytes(net_xml, name=net_file)
    sc = Scenario.parse(scenario)
    config = SimConfig(max_steps=max_steps, detail="full")
    bg = n_background if n_background is not None else default_bg
    sim = rec = cpu = 0.0
    with PursuitWorld(net, sc, config, n_background=bg) as world, out_file.open("wb") as fh:
        policy = make_heuristic(algo, net, sc, seed)
        writer = LogWriter(fh, net_xml=net_xml, run_id=f"bench-{name}")
        t, c = time.perf_counter(), time.process_time()
        frame = world.reset(seed)
        policy.reset(seed)
        sim += time.perf_counter() - t
        cpu += time.process_time() - c
        t = time.perf_counter()
        ep = writer.begin_episode(
            {
                "run_id": f"bench-{name}",
                "episode_id": 0,
                "seed": seed,
                "map_name": name,
                "map_sha256": map_sha256(net_xml),
                "scenario": sc,
                "algo": algo,
                "kind": kind,
                "sim_config": config,
            }
        )
        ep.write_step(frame)
        rec += time.perf_counter() - t
        while not (frame.terminated or frame.truncated):
            t, c = time.perf_counter(), time.process_time()
            decision = policy.act(frame)
            frame = world.step(decision.actions, decision.targets)
            sim += time.perf_counter() - t
            cpu += time.process_time() - c
            t = time.perf_counter()
            ep.write_step(
                frame,
                q_values=decision.q_values,
                attention=decision.attention,
                feature=decision.feature,
            )
            rec += time.perf_counter() - t
        t = time.perf_counter()
        ep.end(world.summary())
        writer.close()
        rec += time.perf_counter() - t
    return sim, rec, int(frame.step), cpu


def run(
    *,
    map_name: str = "grid3x3",
    scenario: str = "P8-E5",
    seed: int = 1,
    max_steps: int = 800,
    algo: str = "random",
    log: Path | None = None,
    episode: int | None = None,
    keep: Path | None = None,
    repeats: int = 3,
    seed_tries: int = 10,
) -> ViewBench:
    """Time ``view`` on one episode (recorded here unless ``log`` is given).

    The view runs ``repeats`` times on the same log; the figures are the median run,
    and the first run (which pays one-off start-up costs) is kept beside it.
    """
    from analysis.rerun_view import select_episode, view_run
    from recorders import open_run

    with tempfile.TemporaryDirectory(prefix="pepcrl-bench-view-") as tmp:
        record_seconds = 0.0
        if log is None:
            log = Path(tmp) / "episode.mcap"
            # The target is stated for a full-length episode: take the first seed from
            # ``seed`` whose episode runs to truncation (at most ``seed_tries`` seeds).
            for k in range(max(1, seed_tries)):
                sim_seconds, record_seconds, steps, sim_cpu = record_episode(
                    log,
                    map_name=map_name,
                    scenario=scenario,
                    algo=algo,
                    seed=seed + k,
                    max_steps=max_steps,
                )
                if steps >= max_steps:
                    break
            sim_source = f"measured here, world + policy, seed {seed + k}"
        else:
            ref = select_episode(open_run(log), episode)
            sim_seconds = float(ref.wall_time_s or 0.0)
            sim_source = "episode summary wall_time_s"
            sim_cpu = 0.0
            if sim_seconds <= 0:
                raise UserError(f"{log}: episode {ref.episode_id} carries no wall time")
        out = keep if keep is not None else Path(tmp) / "episode.rrd"
        results, cpus = [], []
        for _ in range(max(1, repeats)):
            c = time.process_time()
            results.append(view_run(log, episode=episode, sink="save", out=out))
            cpus.append(time.process_time() - c)
        first = results[0]
        mid = sorted(
            range(len(results)), key=lambda i: results[i].load_seconds + results[i].log_seconds
        )[len(results) // 2]
        result = results[mid]
        return ViewBench(
            map_name=result.info.map_name,
            scenario=result.info.scenario,
            algo=result.info.algo,
            steps=result.info.steps,
            n_background_seen=result.stats.rows.get("vehicles/background", 0),
            sim_seconds=sim_seconds,
            record_seconds=record_seconds,
            load_seconds=result.load_seconds,
            log_seconds=result.log_seconds,
            rrd_bytes=out.stat().st_size,
            sim_source=sim_source,
            repeats=len(results),
            first_view_seconds=first.load_seconds + first.log_seconds,
            sim_cpu_seconds=sim_cpu,
            view_cpu_seconds=sorted(cpus)[len(cpus) // 2],
        )


@cli_errors
def bench_view(
    map_name: Annotated[str, typer.Option("--map", help="Map name or .net.xml file.")] = "grid3x3",
    scenario: Annotated[str, typer.Option(help="P<N>-E<M>.")] = "P8-E5",
    seed: Annotated[
        int, typer.Option(help="First seed to try; the first that runs to truncation is used.")
    ] = 1,
    max_steps: Annotated[int, typer.Option(help="Truncation step count.")] = 800,
    algo: Annotated[
        str,
        typer.Option(help="Heuristic to simulate (random runs long; greedy ends early)."),
    ] = "random",
    log: Annotated[
        Path | None,
        typer.Option(exists=True, help="View this recorded run/file instead of simulating."),
    ] = None,
    episode: Annotated[int | None, typer.Option(help="Episode id within --log.")] = None,
    keep: Annotated[Path | None, typer.Option(help="Keep the .rrd here.")] = None,
    repeats: Annotated[int, typer.Option(min=1, help="View runs; the median is shown.")] = 3,
) -> None:
    """Time the Rerun view of one episode against the time it took to simulate."""
    with console.status("simulating and viewing one episode…" if log is None else "viewing…"):
        b = run(
            map_name=map_name,
            scenario=scenario,
            seed=seed,
            max_steps=max_steps,
            algo=algo,
            log=log,
            episode=episode,
            keep=keep,
            repeats=repeats,
        )
    verdict = "[green]ok[/]" if b.ratio < TARGET_RATIO else "[red]over target[/]"
    console.print(
        f"{b.map_name} {b.scenario} {b.algo}, {b.steps} steps, "
        f"background rows {b.n_background_seen}"
    )
    console.print(f"simulation : {b.sim_seconds:8.3f} s  ({b.sim_source})")
    if b.record_seconds:
        console.print(f"recording  : {b.record_seconds:8.3f} s  (MCAP writer)")
    console.print(f"view load  : {b.load_seconds:8.3f} s  (reader)")
    console.print(
        f"view build : {b.log_seconds:8.3f} s  (Rerun recording, {b.rrd_bytes / 1e6:.1f} MB)"
    )
    console.print(
        f"view total : {b.view_seconds:8.3f} s  = {100 * b.ratio:.1f} % of the simulation "
        f"(target < {100 * TARGET_RATIO:.0f} %) {verdict}  \\[median of {b.repeats}]"
    )
    if b.repeats > 1:
        first = b.first_view_seconds / b.sim_seconds if b.sim_seconds > 0 else float("inf")
        console.print(
            f"first view : {b.first_view_seconds:8.3f} s  = {100 * first:.1f} % "
            "(start-up costs included)"
        )
    if b.sim_cpu_seconds > 0:
        console.print(
            f"CPU time   : view {b.view_cpu_seconds:.3f} s / simulation {b.sim_cpu_seconds:.3f} s"
            f" = {100 * b.view_cpu_seconds / b.sim_cpu_seconds:.1f} % (insensitive to other load)"
        )
