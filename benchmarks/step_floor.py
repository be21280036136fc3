"""The ceiling of ``bench env``'s ratio: SUMO's work that a world step asks for outside
``simulationStep()`` (issue 17, line 1).

``bench env`` divides the time in ``simulationStep()`` by the time of the whole world
step. But a step also calls libsumo for what its rules need: one vehicle count per lane
(BV_t), the background vehicles' route indices and waiting times (polled every 5 steps),
``changeTarget`` (a shortest-path search in SUMO) for those near their route's end, the
arrivals, teleports and collisions, the agents' subscription results, their route
changes and, at detail ``full``, every background position. Those calls are SUMO's own
cost, and no Python in the world can remove them without changing what the world does
(and so its frames).

This times every libsumo call a world step makes (each wrapped in a ``perf_counter``
pair, the pair's own cost measured and taken off), over the driver of
``step_sections.py`` (300 steps of P6-E3, 3 rounds, seeds 0 to 2), and prints per step:
the time in ``simulationStep()``, in each kind of libsumo call, and in the world's own
Python (the rest). The last line is the ratio the world would reach if its own Python
cost nothing:

    ceiling = simulationStep / (simulationStep + every other libsumo call)

    .venv/bin/python benchmarks/step_floor.py [MAP] [DETAIL]
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import libsumo
import libsumo._libsumo as raw
from step_sections import ROUNDS, STEPS, play_timed  # (benchmarks/, the script's folder)

import maps
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim import background as B
from pepcrl_tools.sim import world as W

DOMAINS = ("vehicle", "simulation", "route", "lane", "edge")
"""The libsumo domains whose functions are wrapped (through their Python wrappers)."""
BOUND = ("_lane_vehicle_number", "_route_index", "_waiting_time")
"""The compiled getters :mod:`pepcrl_tools.sim.background` binds at import."""


def _wrapper_cost(rounds: int = 5, n: int = 20000) -> tuple[float, float]:
    """Seconds one timing wrapper adds to a call, (in all, inside its timed bracket),
    around a C builtin that does nothing; the least of ``rounds``."""
    acc: dict[str, list[float]] = {}
    plain = abs
    wrapped = _timed(plain, "x", acc)
    full, inside = [], []
    for _ in range(rounds):
        acc["x"][0] = 0.0
        t0 = time.perf_counter()
        for _ in range(n):
            plain(1)
        t1 = time.perf_counter()
        for _ in range(n):
            wrapped(1)
        t2 = time.perf_counter()
        full.append(((t2 - t1) - (t1 - t0)) / n)
        inside.append(acc["x"][0] / n - (t1 - t0) / n)
    return max(0.0, min(full)), max(0.0, min(inside))


def _timed(f: Callable[..., Any], label: str, acc: dict[str, list[float]]) -> Callable[..., Any]:
    slot = acc.setdefault(label, [0.0, 0.0])
    clock = time.perf_counter

    def timed(*a: Any, **k: Any) -> Any:
        t0 = clock()
        try:
            return f(*a, **k)
        finally:
            slot[0] += clock() - t0
            slot[1] += 1

    return timed


def _wrap_all(acc: dict[str, list[float]]) -> None:
    for dom in DOMAINS:
        module = getattr(libsumo, dom)
        for name in dir(module):
            f = getattr(module, name)
            if name.startswith("_") or not callable(f) or isinstance(f, type):
                continue
            setattr(module, name, _timed(f, f"{dom}.{name}", acc))
    libsumo.simulationStep = _timed(libsumo.simulationStep, "simulationStep", acc)
    for name in BOUND:
        setattr(B, name, _timed(getattr(B, name), name.strip("_"), acc))
    raw.vehicle_getPosition = _timed(raw.vehicle_getPosition, "vehicle.getPosition", acc)


def main() -> None:
    map_name = sys.argv[1] if len(sys.argv) > 1 else "grid3x3"
    detail = sys.argv[2] if len(sys.argv) > 2 else "agents"
    path, n_bg, _ = maps.resolve(map_name)
    sc = Scenario.parse("P6-E3")
    world = W.PursuitWorld(
        RoadNetwork.from_file(path), sc, SimConfig(detail=detail), n_background=n_bg or 0
    )
    overhead, bracket = _wrapper_cost()
    acc: dict[str, list[float]] = {}
    _wrap_all(acc)
    rounds: list[dict[str, float]] = []
    try:
        for r in range(ROUNDS):
            frame = world.reset(seed=r)
            for slot in acc.values():
                slot[0] = slot[1] = 0.0
            total, n = play_timed(world, frame, STEPS)
            # the wrappers of calls made outside the timed steps are not in `total`
            calls = sum(c for _, c in acc.values())
            row = {k: max(0.0, s - c * bracket) / n * 1e6 for k, (s, c) in acc.items() if c}
            row["calls per step"] = calls / n
            row["TOTAL"] = (total - calls * overhead) / n * 1e6
            rounds.append(row)
    finally:
        world.close()
    keys = sorted(
        {k for r in rounds for k in r} - {"TOTAL", "calls per step", "simulationStep"},
        key=lambda k: -statistics.median(r.get(k, 0.0) for r in rounds),
    )

    def med(k: str) -> float:
        return statistics.median(r.get(k, 0.0) for r in rounds)

    print(f"{map_name}, detail {detail}: us per world step, median of {ROUNDS} rounds")
    print(f"  (timing wrapper: {overhead * 1e9:.0f} ns a call, {bracket * 1e9:.0f} inside its "
          "bracket; taken off)")  # fmt: skip
    print(f"  {'simulationStep':34s} {med('simulationStep'):7.1f}")
    other = 0.0
    for k in keys:
        other += med(k)
        if med(k) >= 0.1:
            print(f"  {k:34s} {med(k):7.1f}")
    total = med("TOTAL")
    sumo = med("simulationStep")
    python = total - sumo - other
    print(f"  {'libsumo outside simulationStep':34s} {other:7.1f}")
    own = "the world's own Python"
    print(f"  {own:34s} {python:7.1f}")
    print(f"  {'TOTAL':34s} {total:7.1f}  ({med('calls per step'):.0f} libsumo calls a step)")
    print(f"  world / bare = {sumo / total:.3f}; ceiling with no Python = "
          f"{sumo / (sumo + other):.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
