"""``pepcrl-tools bench env``: world steps/s against bare ``simulationStep()`` steps/s.

For each map the world is reset (background traffic at full count, warm-up done), then
``steps`` world steps are timed with every pursuer driving straight towards its nearest
evader; the world is reset again with the same seed, every subscription is dropped, and
the same number of bare ``libsumo.simulationStep()`` calls are timed on the same map and
vehicles. So that the bare run keeps its vehicles without our re-routing, each background
vehicle first gets a long random route (untimed). Rounds alternate the two so that machine noise hits both alike.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np


@dataclass
class EnvBench:
    map_name: str
    detail: str
    n_background: int
    world_sps: float
    bare_sps: float
    world_vehicles: float
    bare_vehicles: float

    @property
    def ratio(self) -> float:
        return self.world_sps / self.bare_sps


def bench_map(
    map_name: str, *, steps: int = 300, rounds: int = 3, scenario: str = "P6-E3", detail: str = "full"
) -> EnvBench:
    import libsumo

    import maps
    from pepcrl_tools.agents.heuristics import nearest_targets
    from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
    from pepcrl_tools.sim.world import PursuitWorld

    path, n_bg, name = maps.resolve(map_name)
    sc = Scenario.parse(scenario)
    world = PursuitWorld(RoadNetwork.from_file(path), sc, SimConfig(detail=detail), n_background=n_bg or 0)
    straight = np.ones(sc.n_pursuers, np.int64)
    t_world = t_bare = 0.0
    n_world = n_bare = 0
    veh_w: list[int] = []
    veh_b: list[int] = []
    rng = np.random.default_rng(0)
    try:
        for r in range(rounds):
            frame = world.reset(seed=r)
            t0 = time.perf_counter()
            for _ in range(steps):
                frame = world.step(straight, nearest_targets(frame))
                n_world += 1
                if frame.terminated or frame.truncated:
                    break
            t_world += time.perf_counter() - t0
            veh_w.append(libsumo.vehicle.getIDCount())
            world.reset(seed=r)
            _make_bare(world, rng)
            t0 = time.perf_counter()
            for _ in range(steps):
                libsumo.simulationStep()
            t_bare += time.perf_counter() - t0
            n_bare += steps
            veh_b.append(libsumo.vehicle.getIDCount())
    finally:
        world.close()
    return EnvBench(
        map_name=name,
        detail=detail,
        n_background=n_bg or 0,
        world_sps=n_world / t_world,
        bare_sps=n_bare / t_bare,
        world_vehicles=float(np.mean(veh_w)),
        bare_vehicles=float(np.mean(veh_b)),
    )


def _make_bare(world, rng: np.random.Generator) -> None:
    """Drop every subscription and give each vehicle a route longer than the timed run."""
    import libsumo

    net = world.network
    for lane_id in libsumo.lane.getIDList():
        libsumo.lane.unsubscribe(lane_id)
    for vid in libsumo.vehicle.getIDList():
        libsumo.vehicle.unsubscribe(vid)
        road = libsumo.vehicle.getRoadID(vid)
        e = net.edge_index.get(road)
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
