"""``pepcrl-tools bench env``: world steps/s against bare ``simulationStep()`` steps/s.

For each map the world is reset (background traffic at its full count, warm-up done) and
``steps`` world steps are timed, every pursuer driving straight with its nearest evader
as target. Inside the same steps the time spent in ``libsumo.simulationStep()`` alone is
timed too: that is SUMO's bare cost for exactly the same map, vehicles and states, and
``ratio = world steps/s / bare steps/s`` is the share of the world's time that SUMO
itself takes (1.0 would mean no overhead at all).

A second, separate bare run (the same reset, every subscription dropped, each vehicle
given a long random route so none leaves, nothing but ``simulationStep()``) is printed
for reference; its traffic differs from the world's, so it is not the ratio's baseline.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class EnvBench:
    map_name: str
    detail: str
    n_background: int
    world_sps: float
    bare_sps: float
    separate_bare_sps: float
    vehicles: float

    @property
    def ratio(self) -> float:
        return self.world_sps / self.bare_sps


def bench_map(
    map_name: str,
    *,
    steps: int = 300,
    rounds: int = 3,
    scenario: str = "P6-E3",
    detail: str = "full",
) -> EnvBench:
    import libsumo

    import maps
    from pepcrl_tools.agents.heuristics import nearest_targets
    from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
    from pepcrl_tools.sim.world import PursuitWorld

    path, n_bg, name = maps.resolve(map_name)
    sc = Scenario.parse(scenario)
    world = PursuitWorld(
        RoadNetwork.from_file(path),
        sc,
        SimConfig(detail="agents" if detail == "agents" else "full"),
        n_background=n_bg or 0,
    )
    straight = np.ones(sc.n_pursuers, np.int64)
    clock = {"sumo": 0.0}
    raw_step = libsumo.simulationStep

    def timed_step(t: float = 0.0) -> Any:
        t0 = time.perf_counter()
        out = raw_step(t)
        clock["sumo"] += time.perf_counter() - t0
        return out

    t_world = t_sep = 0.0
    n_world = n_sep = 0
    vehicles: list[int] = []
    rng = np.random.default_rng(0)
    try:
        for r in range(rounds):
            frame = world.reset(seed=r)
            clock["sumo"] = 0.0
            libsumo.simulationStep = timed_step
            t0 = time.perf_counter()
            try:
                for _ in range(steps):
                    frame = world.step(straight, nearest_targets(frame))
                    n_world += 1
                    if frame.terminated or frame.truncated:
                        break
            finally:
                libsumo.simulationStep = raw_step
            t_world += time.perf_counter() - t0
            t_bare_in_world = clock["sumo"]
            vehicles.append(libsumo.vehicle.getIDCount())
            world.reset(seed=r)
            _make_bare(world, rng)
            t0 = time.perf_counter()
            for _ in range(steps):
                raw_step()
            t_sep += time.perf_counter() - t0
            n_sep += steps
            clock.setdefault("bare_total", 0.0)
            clock["bare_total"] += t_bare_in_world
    finally:
        libsumo.simulationStep = raw_step
        world.close()
    return EnvBench(
        map_name=name,
        detail=detail,
        n_background=n_bg or 0,
        world_sps=n_world / t_world,
        bare_sps=n_world / clock["bare_total"],
        separate_bare_sps=n_sep / t_sep,
        vehicles=float(np.mean(vehicles)),
    )


def _make_bare(world: Any, rng: np.random.Generator) -> None:
    """Drop every subscription and give each vehicle a route longer than the timed run."""
    import libsumo

    net = world.network
    for lane_id in libsumo.lane.getIDList():
        libsumo.lane.unsubscribe(lane_id)
    for vid in libsumo.vehicle.getIDList():
        libsumo.vehicle.unsubscribe(vid)
        e = net.edge_index.get(libsumo.vehicle.getRoadID(vid))
        if e is None:
            continue
        path = [e]
        for _ in range(80):
            succ = net.successors(path[-1])
            path.append(succ[int(rng.integers(len(succ)))])
        try:
            libsumo.vehicle.setRoute(vid, [net.edges[x].id for x in path])
        except libsumo.TraCIException:
            continue
