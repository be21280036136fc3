"""``pepcrl-tools bench heuristics``: SR, mean steps, jams and teleports of the heuristics.

Each (map, scenario) cell and each (policy, capture rule) pair plays the same seeded
episodes (episode k of seed S uses ``episode_seed(S, k)``, as ``record`` does), in
worker processes, with the map's default background. The table prints success rate
with its Wilson 95 % interval, mean steps (a failure counts at the step limit), the
share of agent steps spent standing still (pursuers and evaders, below 0.1 m/s), the
background vehicles the world took out of jams, collisions, and the teleports SUMO
needed (all vehicles / pursuers and evaders).

    pepcrl-tools bench heuristics --map grid3x3,grid4x5,city --scenario P6-E3,P7-E4,P8-E5
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Annotated

import typer
from rich.table import Table

from analysis.stats import wilson_interval
from pepcrl_tools.cli.common import cli_errors, console


@dataclass
class HeuristicResult:
    map_name: str
    scenario: str
    policy: str
    capture: str
    episodes: int
    successes: int
    mean_steps: float
    still_share: float
    """Share of agent steps (pursuers, and evaders until captured) spent standing still."""
    pursuer_still_share: float
    unjams: int
    collisions: int
    teleports: int
    agent_teleports: int
    seconds: float

    @property
    def sr(self) -> float:
        return self.successes / self.episodes

    def wilson(self, z: float = 1.96) -> tuple[float, float]:
        return wilson_interval(self.successes, self.episodes, z)


def run(
    *,
    map_name: str = "grid3x3",
    scenario: str = "P6-E3",
    episodes: int = 30,
    seed: int = 0,
    policies: tuple[str, ...] = ("greedy", "random"),
    captures: tuple[str, ...] = ("swept", "point"),
    workers: int = 2,
) -> list[HeuristicResult]:
    import time

    import numpy as np

    import maps
    from pepcrl_tools.agents.heuristics import make_heuristic
    from pepcrl_tools.runner import WorldSpec, episode_seed, run_parallel
    from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig

    path, n_bg, _ = maps.resolve(map_name)
    if n_bg is None:
        n_bg = maps.default_background(RoadNetwork.from_file(path))
    sc = Scenario.parse(scenario)
    jobs = [(k, episode_seed(seed, k)) for k in range(episodes)]
    out = []
    for policy in policies:
        for capture in captures:
            spec = WorldSpec(
                net_path=str(path),
                scenario=sc,
                sim=SimConfig(capture_rule=capture, detail="agents"),  # type: ignore[arg-type]
                n_background=n_bg,
                policy_factory=functools.partial(make_heuristic, policy),
            )
            t0 = time.perf_counter()
            results = [r.summary for r in run_parallel(spec, jobs, workers)]
            limit = spec.sim.max_steps
            p_still = sum(int(np.sum(s.pursuer_still_steps)) for s in results)
            still = p_still + sum(int(np.sum(s.evader_still_steps)) for s in results)
            p_steps = sum(s.steps * sc.n_pursuers for s in results)
            # evaders count until their capture (or the episode's end)
            e_steps = 0
            for s in results:
                caught = {c.evader: c.step for c in s.captures}
                e_steps += sum(caught.get(m, s.steps) for m in range(sc.n_evaders))
            out.append(
                HeuristicResult(
                    map_name=map_name,
                    scenario=sc.name,
                    policy=policy,
                    capture=capture,
                    episodes=episodes,
                    successes=sum(s.success for s in results),
                    mean_steps=sum(s.steps if s.success else limit for s in results) / episodes,
                    still_share=still / max(1, p_steps + e_steps),
                    pursuer_still_share=p_still / max(1, p_steps),
                    unjams=sum(s.background_unjams for s in results),
                    collisions=sum(s.collisions for s in results),
                    teleports=sum(s.teleports for s in results),
                    agent_teleports=sum(s.agent_teleports for s in results),
                    seconds=time.perf_counter() - t0,
                )
            )
    return out


@cli_errors
def bench_heuristics(
    map_name: Annotated[
        str, typer.Option("--map", help="Map name(s), comma-separated, or a .net.xml file.")
    ] = "grid3x3",
    scenario: Annotated[str, typer.Option(help="Scenario(s), comma-separated.")] = "P6-E3",
    episodes: Annotated[int, typer.Option(min=1)] = 30,
    seed: Annotated[int, typer.Option()] = 0,
    workers: Annotated[int, typer.Option(min=1)] = 2,
) -> None:
    """SR, mean steps, stand-still share and teleports of greedy and random, both capture
    rules, for every map x scenario cell."""
    cells = [(m, s) for m in map_name.split(",") for s in scenario.split(",")]
    table = Table(title=f"bench heuristics: {episodes} episodes a cell, seed {seed}")
    columns = (
        "map", "scenario", "policy", "capture", "SR", "95% CI", "mean steps", "still",
        "pursuers still", "unjams", "collisions", "teleports (all/agents)", "s",
    )  # fmt: skip
    for col in columns:
        table.add_column(col, justify="left" if col in ("map", "scenario") else "right")
    for m, s in cells:
        rows = run(map_name=m, scenario=s, episodes=episodes, seed=seed, workers=workers)
        for r in rows:
            lo, hi = r.wilson()
            cells_ = (
                r.map_name, r.scenario, r.policy, r.capture, f"{r.sr:.2f}", f"{lo:.2f}-{hi:.2f}",
                f"{r.mean_steps:.1f}", f"{r.still_share:.2f}", f"{r.pursuer_still_share:.2f}",
                str(r.unjams), str(r.collisions), f"{r.teleports}/{r.agent_teleports}",
                f"{r.seconds:.0f}",
            )  # fmt: skip
            table.add_row(*cells_)
            if len(cells) > 1:  # a long sweep: each row as it is done
                console.print("  ".join(cells_), highlight=False)
    console.print(table)
