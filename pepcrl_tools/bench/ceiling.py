"""The ceiling of ``bench env``'s ratio: SUMO's work a world step asks for outside
``simulationStep()`` (issue 17).

``bench env`` divides the time in ``simulationStep()`` by the time of the whole world
step. But a step also calls libsumo for what its rules need: one vehicle count per lane
(BV_t), the background vehicles' route indices and waiting times (polled every 5 steps),
``changeTarget`` (a shortest-path search in SUMO) for those near their route's end, the
arrivals, teleports and collisions, the agents' state (five getters each) and route
changes and, at detail ``full``, every background position. Those calls are SUMO's own
cost; no Python in the world can remove them without changing what the world does (its
frames). Where :mod:`pepcrl_tools.sim.fastpath` is on, the per-object getters run in its
compiled loops, each timed here as one call (``compiled.*``): SUMO's work without the
bindings' cost per call, which is what raised the ceiling.

:func:`libsumo_calls` times every libsumo call a world step makes, each wrapped in a
``perf_counter`` pair whose own cost is measured and taken off, and restores the
functions afterwards. Its :attr:`CallFigures.ceiling` is the ratio the world would
reach if its own Python cost nothing: simulationStep / (simulationStep + every other
libsumo call).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

DOMAINS = ("vehicle", "simulation", "route", "lane", "edge")
"""The libsumo domains whose functions are wrapped (through their Python wrappers)."""
BOUND = ("_lane_vehicle_number", "_route_index", "_waiting_time")
"""The compiled getters :mod:`pepcrl_tools.sim.background` binds at import."""
BOUND_AGENTS = ("_lane_id", "_lane_position", "_position", "_speed", "_angle")
"""The compiled getters :mod:`pepcrl_tools.sim.observe` binds at import (the agents')."""
COMPILED = ("lane_counts", "route_due", "jam_poll", "positions", "agents", "change_target")
"""The loops of :mod:`pepcrl_tools.sim.fastpath`'s library, each timed as one call (all
of it libsumo's getters, but for a few ns of ctypes)."""


@dataclass(frozen=True, kw_only=True)
class CallFigures:
    """Microseconds a world step, medians over rounds."""

    map_name: str
    detail: str
    sumo_us: float
    """In ``simulationStep()``."""
    calls_us: dict[str, float]
    """In each other libsumo function, by name, largest first."""
    total_us: float
    """The whole step (the wrappers' cost taken off)."""
    calls_per_step: float
    wrapper_ns: float
    """What one wrapper adds to a call (taken off)."""

    @property
    def outside_us(self) -> float:
        """In libsumo outside ``simulationStep()``."""
        return sum(self.calls_us.values())

    @property
    def python_us(self) -> float:
        """The world's own: neither ``simulationStep()`` nor another libsumo call."""
        return self.total_us - self.sumo_us - self.outside_us

    @property
    def ratio(self) -> float:
        return self.sumo_us / self.total_us

    @property
    def ceiling(self) -> float:
        """The ratio with the world's own Python at zero."""
        return self.sumo_us / (self.sumo_us + self.outside_us)


def timed(f: Callable[..., Any], slot: list[float]) -> Callable[..., Any]:
    """``f``, adding each call's seconds and one call to ``slot`` ([seconds, calls])."""
    clock = time.perf_counter

    def timed(*a: Any, **k: Any) -> Any:
        t0 = clock()
        try:
            return f(*a, **k)
        finally:
            slot[0] += clock() - t0
            slot[1] += 1

    return timed


def wrapper_cost(rounds: int = 5, n: int = 20000) -> tuple[float, float]:
    """Seconds one timing wrapper adds to a call, (in all, inside its timed bracket),
    around a C builtin that does nothing; the least of ``rounds``."""
    slot = [0.0, 0.0]
    plain = abs
    wrapped = timed(plain, slot)
    full, inside = [], []
    for _ in range(rounds):
        slot[0] = 0.0
        t0 = time.perf_counter()
        for _ in range(n):
            plain(1)
        t1 = time.perf_counter()
        for _ in range(n):
            wrapped(1)
        t2 = time.perf_counter()
        full.append(((t2 - t1) - (t1 - t0)) / n)
        inside.append(slot[0] / n - (t1 - t0) / n)
    return max(0.0, min(full)), max(0.0, min(inside))


@contextmanager
def wrapped_libsumo(acc: dict[str, list[float]]) -> Iterator[None]:
    """Every libsumo function the world calls adds its seconds and calls to
    ``acc[name]`` ([seconds, calls]) while inside; the originals are put back after."""
    import libsumo
    import libsumo._libsumo as raw

    from pepcrl_tools.sim import background, fastpath, observe

    saved: list[tuple[Any, str, Any]] = []

    def wrap(owner: Any, name: str, label: str) -> None:
        f = getattr(owner, name)
        saved.append((owner, name, f))
        setattr(owner, name, timed(f, acc.setdefault(label, [0.0, 0.0])))

    try:
        for dom in DOMAINS:
            module = getattr(libsumo, dom)
            for name in dir(module):
                f = getattr(module, name)
                if not name.startswith("_") and callable(f) and not isinstance(f, type):
                    wrap(module, name, f"{dom}.{name}")
        wrap(libsumo, "simulationStep", "simulationStep")
        for name in BOUND:
            wrap(background, name, name.strip("_"))
        for name in BOUND_AGENTS:
            wrap(observe, name, "vehicle." + name.strip("_"))
        wrap(raw, "vehicle_getPosition", "vehicle.getPosition")
        lib = fastpath.library()
        if lib is not None:
            for name in COMPILED:
                wrap(lib, name, "compiled." + name)
        yield
    finally:
        for owner, name, f in reversed(saved):
            setattr(owner, name, f)


def libsumo_calls(
    map_name: str,
    *,
    steps: int = 300,
    rounds: int = 3,
    scenario: str = "P6-E3",
    detail: str = "agents",
) -> CallFigures:
    """Time a world's libsumo calls over ``steps`` steps of ``rounds`` episodes (seeds 0,
    1, ...), every pursuer driving straight with its nearest evader as target (chosen
    outside the timed call)."""
    from pepcrl_tools.bench.env import play_timed, timing_world

    world, name, _ = timing_world(map_name, scenario, detail)
    overhead, bracket = wrapper_cost()
    acc: dict[str, list[float]] = {}
    per_round: list[dict[str, float]] = []
    try:
        with wrapped_libsumo(acc):
            for r in range(max(1, rounds)):
                frame = world.reset(seed=r)
                for slot in acc.values():
                    slot[0] = slot[1] = 0.0
                total, n = play_timed(world, frame, steps)
                calls = sum(c for _, c in acc.values())
                row = {k: max(0.0, s - c * bracket) / n * 1e6 for k, (s, c) in acc.items() if c}
                row[" calls"] = calls / n
                row[" total"] = (total - calls * overhead) / n * 1e6
                per_round.append(row)
    finally:
        world.close()

    def med(key: str) -> float:
        return statistics.median(r.get(key, 0.0) for r in per_round)

    names = {k for r in per_round for k in r if not k.startswith(" ")} - {"simulationStep"}
    calls_us = {k: med(k) for k in sorted(names, key=lambda k: -med(k)) if med(k) > 0}
    return CallFigures(map_name=name, detail=detail, sumo_us=med("simulationStep"),
                       calls_us=calls_us, total_us=med(" total"),
                       calls_per_step=med(" calls"), wrapper_ns=overhead * 1e9)  # fmt: skip
