"""``pepcrl-tools bench heuristics``: SR, mean steps and teleports of the heuristics.

Each (policy, capture rule) pair plays the same seeded episodes (episode k of seed S
uses ``episode_seed(S, k)``, as ``record`` does), in worker processes, and the table
prints success rate with its Wilson 95 % interval, mean steps (a failure counts at the
step limit), and the teleports SUMO needed (all vehicles / pursuers and evaders).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Annotated

import typer
from rich.table import Table

from pepcrl_tools.cli.common import cli_errors, console


@dataclass
class HeuristicResult:
    policy: str
    capture: str
    episodes: int
    successes: int
    mean_steps: float
    teleports: int
    agent_teleports: int
    seconds: float

    @property
    def sr(self) -> float:
        return self.successes / self.episodes

    def wilson(self, z: float = 1.96) -> tuple[float, float]:
        n, p = self.episodes, self.sr
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return centre - half, centre + half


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

    import maps
    from pepcrl_tools.agents.heuristics import make_heuristic
    from pepcrl_tools.runner import WorldSpec, episode_seed, run_parallel
    from pepcrl_tools.sim import Scenario, SimConfig

    path, n_bg, _ = maps.resolve(map_name)
    sc = Scenario.parse(scenario)
    jobs = [(k, episode_seed(seed, k)) for k in range(episodes)]
    out = []
    for policy in policies:
        for capture in captures:
            spec = WorldSpec(
                net_path=str(path),
                scenario=sc,
                sim=SimConfig(capture_rule=capture, detail="agents"),  # type: ignore[arg-type]
                n_background=n_bg or 0,
                policy_factory=functools.partial(make_heuristic, policy),
            )
            t0 = time.perf_counter()
            results = list(run_parallel(spec, jobs, workers))
            limit = spec.sim.max_steps
            out.append(
                HeuristicResult(
                    policy=policy,
                    capture=capture,
                    episodes=episodes,
                    successes=sum(r.summary.success for r in results),
                    mean_steps=sum(r.summary.steps if r.summary.success else limit for r in results)
                    / episodes,
                    teleports=sum(r.summary.teleports for r in results),
                    agent_teleports=sum(r.summary.agent_teleports for r in results),
                    seconds=time.perf_counter() - t0,
                )
            )
    return out


@cli_errors
def bench_heuristics(
    map_name: Annotated[str, typer.Option("--map")] = "grid3x3",
    scenario: Annotated[str, typer.Option()] = "P6-E3",
    episodes: Annotated[int, typer.Option()] = 30,
    seed: Annotated[int, typer.Option()] = 0,
    workers: Annotated[int, typer.Option(min=1)] = 2,
) -> None:
    """SR, mean steps and teleports of greedy and random under both capture rules."""
    rows = run(map_name=map_name, scenario=scenario, episodes=episodes, seed=seed, workers=workers)
    table = Table(
        title=f"bench heuristics: {map_name} {scenario}, {episodes} episodes, seed {seed}"
    )
    for col in ("policy", "capture", "SR", "95% CI", "mean steps", "teleports (all/agents)", "s"):
        table.add_column(col, justify="right")
    for r in rows:
        lo, hi = r.wilson()
        table.add_row(
            r.policy,
            r.capture,
            f"{r.sr:.2f}",
            f"{lo:.2f}-{hi:.2f}",
            f"{r.mean_steps:.1f}",
            f"{r.teleports}/{r.agent_teleports}",
            f"{r.seconds:.0f}",
        )
    console.print(table)
