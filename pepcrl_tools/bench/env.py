"""``pepcrl-tools bench env``: world steps/s against bare ``simulationStep()`` steps/s.

For each map the world is reset (background traffic at its full count, warm-up done) and
``steps`` world steps are timed, every pursuer driving straight with its nearest evader
as target (chosen outside the timed calls: only ``world.step`` is timed). Inside the
same steps the time spent in ``libsumo.simulationStep()`` alone is
timed too: that is SUMO's bare cost for exactly the same map, vehicles and states, and
``ratio = world steps/s / bare steps/s`` is the share of the world's time that SUMO
itself takes (1.0 would mean no overhead at all).

``--profile`` prints instead where the microseconds of one world step go, and of one
recorded step (the world step plus writing its frame at detail ``full``), from cProfile
(:func:`profile_map`): the functions with the most time of their own per step.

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


def timing_world(map_name: str, scenario: str, detail: str) -> tuple[Any, str, int]:
    """The world the timing benchmarks step (``bench env``, its ``--ceiling``,
    ``benchmarks/step_sections.py``): the map's background at its full count, detail
    ``agents`` or ``full``; with the map's name and background count."""
    import maps
    from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
    from pepcrl_tools.sim.world import PursuitWorld

    path, n_bg, name = maps.resolve(map_name)
    world = PursuitWorld(
        RoadNetwork.from_file(path),
        Scenario.parse(scenario),
        SimConfig(detail="agents" if detail == "agents" else "full"),
        n_background=n_bg or 0,
    )
    return world, name, n_bg or 0


def play_timed(world: Any, frame: Any, steps: int) -> tuple[float, int]:
    """Seconds inside ``world.step`` over up to ``steps`` steps from ``frame``, and the
    steps taken: every pursuer straight, its nearest evader as target (the driver's part,
    chosen outside the timed call)."""
    from pepcrl_tools.agents.heuristics import nearest_targets

    straight = np.ones(world.scenario.n_pursuers, np.int64)
    clock = time.perf_counter
    total, n = 0.0, 0
    for _ in range(steps):
        targets = nearest_targets(frame)
        t0 = clock()
        frame = world.step(straight, targets)
        total += clock() - t0
        n += 1
        if frame.terminated or frame.truncated:
            break
    return total, n


def bench_map(
    map_name: str,
    *,
    steps: int = 300,
    rounds: int = 3,
    scenario: str = "P6-E3",
    detail: str = "full",
) -> EnvBench:
    import libsumo

    world, name, n_bg = timing_world(map_name, scenario, detail)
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
            try:
                dt, n = play_timed(world, frame, steps)
                t_world += dt
                n_world += n
            finally:
                libsumo.simulationStep = raw_step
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


@dataclass(frozen=True, kw_only=True)
class ProfileRow:
    """One function's share of a profiled step."""

    function: str
    """``file:line(name)``, shortened to the package path, or the C function's name."""
    calls_per_step: float
    """Calls per step."""
    own_us: float
    """Microseconds per step spent in the function itself (cProfile's tottime)."""
    cum_us: float
    """Microseconds per step spent in it and everything it calls (cumtime)."""


@dataclass(frozen=True, kw_only=True)
class StepProfile:
    """Where the microseconds of one step go (cProfile over many steps, per step)."""

    map_name: str
    detail: str
    recorded: bool
    """True: the step includes writing its frame to an in-memory MCAP log."""
    steps: int
    total_us: float
    """Profiled microseconds per step (profiler overhead included)."""
    rows: list[ProfileRow]


def _label(func: tuple[str, int, str]) -> str:
    path, line, name = func
    if path == "~":
        return name  # a C function: "<method 'x' of 'y' objects>" or "<built-in ...>"
    for root in ("pepcrl_tools/", "recorders/", "site-packages/"):
        if root in path:
            tail = path.split(root, 1)[1]
            path = tail if root == "site-packages/" else root + tail
            break
    return f"{path}:{line}({name})"


def profile_map(
    map_name: str,
    *,
    steps: int = 300,
    scenario: str = "P6-E3",
    detail: str = "agents",
    recorded: bool = False,
    top: int = 15,
    seed: int = 0,
    rounds: int = 3,
) -> StepProfile:
    """cProfile ``steps`` world steps (the greedy policy's decisions are made outside the
    profile); with ``recorded`` each frame is also written to an in-memory MCAP log
    (at detail ``full`` unless asked otherwise). The same episode is profiled ``rounds``
    times; each figure is the median over the rounds (a shared machine's load moves
    single rounds by tens of percent)."""
    import cProfile
    import hashlib
    import io
    import pstats

    import maps
    from pepcrl_tools.agents.heuristics import make_heuristic
    from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
    from pepcrl_tools.sim.world import PursuitWorld
    from recorders.writer import LogWriter

    path, n_bg, name = maps.resolve(map_name)
    net_xml = open(path, "rb").read()
    net = RoadNetwork.from_bytes(net_xml, name=path)
    sc = Scenario.parse(scenario)
    config = SimConfig(detail="agents" if detail == "agents" else "full", max_steps=10**6)
    world = PursuitWorld(net, sc, config, n_background=n_bg or 0)
    policy = make_heuristic("greedy", net, sc, seed)
    per_round: list[dict[Any, tuple[float, float, float]]] = []
    totals: list[float] = []
    done = 0
    try:
        for _ in range(max(1, rounds)):
            prof = cProfile.Profile()
            log = LogWriter(io.BytesIO(), run_id="profile", net_xml=net_xml, wall_times=False)
            frame = world.reset(seed=seed)
            policy.reset(seed)
            ep = None
            if recorded:
                ep = log.begin_episode(
                    {
                        "run_id": "profile",
                        "episode_id": 0,
                        "seed": seed,
                        "map_name": name,
                        "map_sha256": hashlib.sha256(net_xml).hexdigest(),
                        "scenario": sc,
                        "algo": "greedy",
                        "kind": "eval",
                        "sim_config": config,
                    }  # fmt: skip
                )
                ep.write_step(frame)
            done = 0
            for _ in range(steps):
                d = policy.act(frame)
                prof.enable()
                frame = world.step(d.actions, d.targets)
                if ep is not None:
                    ep.write_step(frame)
                prof.disable()
                done += 1
                if frame.terminated or frame.truncated:
                    break
            if ep is not None:
                prof.enable()
                ep._drain()  # the frames still held count toward the steps profiled
                prof.disable()
            raw: dict[Any, Any] = pstats.Stats(prof).stats  # type: ignore[attr-defined]
            per_round.append(
                {f: (v[1] / done, v[2] / done * 1e6, v[3] / done * 1e6) for f, v in raw.items()}
            )
            totals.append(sum(v[2] for v in raw.values()) / done * 1e6)
    finally:
        world.close()

    def med(func: Any, k: int) -> float:
        return float(np.median([r.get(func, (0.0, 0.0, 0.0))[k] for r in per_round]))

    funcs = set().union(*per_round)
    ranked = sorted(funcs, key=lambda f: med(f, 1), reverse=True)[:top]
    rows = [
        ProfileRow(
            function=_label(f), calls_per_step=med(f, 0), own_us=med(f, 1), cum_us=med(f, 2)
        )  # fmt: skip
        for f in ranked
    ]
    return StepProfile(map_name=name, detail=config.detail, recorded=recorded, steps=done,
                       total_us=float(np.median(totals)), rows=rows)  # fmt: skip
