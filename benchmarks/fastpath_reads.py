"""Each read of a world step, through libsumo's bindings and compiled (issue 17).

On one map's world (P6-E3 at detail ``full``, its background at full count), after 50
steps, each read the world makes is timed both ways in alternating rounds on the same
simulation state: the lane counts of BV_t (one getter per lane), the agents' state
(five getters per agent; the bindings' path is ``observe.read_agents`` with the
compiled reads off), the background positions (one per vehicle) and a background poll
(route index of every vehicle, and the due test). A micro-benchmark: the same calls
over and over, so caches stay warm, unlike inside a step after ``simulationStep()``;
``bench env`` and ``benchmarks/step_sections.py`` give the figures in place. Prints the
median over rounds of the microseconds a call, the range, and the ratio.

    .venv/bin/python benchmarks/fastpath_reads.py [MAP] [--rounds 7] [--calls 2000]
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import time
from collections.abc import Callable
from typing import Any

import libsumo._libsumo as raw
import numpy as np

from pepcrl_tools.bench.env import timing_world
from pepcrl_tools.sim import background, fastpath, observe


def _per_call(f: Callable[[], Any], calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        f()
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("map", nargs="?", default="grid3x3")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    if fastpath.library() is None:
        raise SystemExit(f"the compiled reads are off here: {fastpath.status()}")
    w, name, n_bg = timing_world(args.map, "P6-E3", "full")
    try:
        w.reset(seed=0)
        for _ in range(50):
            w.step(np.ones(w.scenario.n_pursuers, np.int64), np.zeros(w.scenario.n_pursuers))
        fast = w._fast
        assert fast is not None
        ids, bg_sorted, rows = w._count_ids, w._bg_sorted, w._bg_all

        def bound_lanes() -> Any:
            counts = np.fromiter(map(raw.lane_getLastStepVehicleNumber, ids), np.int64, len(ids))
            return np.bincount(w._count_target, weights=counts, minlength=w.network.n_lanes)

        def bound_agents() -> Any:
            w._fast = None
            try:
                return observe.read_agents(w)
            finally:
                w._fast = fast

        def bound_positions() -> Any:
            xy = itertools.chain.from_iterable(map(raw.vehicle_getPosition, bg_sorted))
            return np.fromiter(xy, np.float32, 2 * len(bg_sorted))

        def bound_poll() -> Any:
            index = np.fromiter(map(background._route_index, w._bg_ids), np.int64)
            return np.flatnonzero((index >= 0) & (w._bg_route_len - 2 <= index)).tolist()

        reads = {
            f"lane counts ({len(ids)} lanes)": (bound_lanes, fast.lane_counts),
            f"agents' state ({len(w._agent_ids)} agents)": (bound_agents, fast.agents),
            f"background positions ({n_bg})": (bound_positions, fast.positions),
            f"background poll ({n_bg} route indices)": (bound_poll, lambda: fast.route_due(None)),
        }
        figures: dict[str, tuple[list[float], list[float]]] = {k: ([], []) for k in reads}
        for _ in range(args.rounds):
            for label, (bound, compiled) in reads.items():
                figures[label][0].append(_per_call(bound, args.calls))
                figures[label][1].append(_per_call(compiled, args.calls))
        del rows
    finally:
        w.close()
    print(f"{name}: us a call, median of {args.rounds} rounds of {args.calls} calls (range)")
    for label, (b, c) in figures.items():
        mb, mc = statistics.median(b), statistics.median(c)
        print(
            f"  {label:36s} bindings {mb:7.2f} ({min(b):.2f}-{max(b):.2f})"
            f"  compiled {mc:6.2f} ({min(c):.2f}-{max(c):.2f})  {mb / mc:4.1f}x"
        )


if __name__ == "__main__":
    main()
