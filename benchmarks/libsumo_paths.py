"""Every libsumo path for what the world reads each step, timed on one map (issue 17, item 2).

After one world reset (background at full count, agents inserted), each path reads the
same thing from the same simulation state, in alternating blocks of calls, 3 rounds:

* lane counts: the per-lane getter through libsumo's Python wrapper (``lane.get...``),
  the same getter called on ``libsumo._libsumo`` directly, edge-level counts on the
  edges (one call per edge instead of per lane), and one context subscription per
  junction (vehicles within the junction's reach, their lane id) read back as dicts;
* background positions: ``vehicle.getPosition`` per vehicle, the raw ``_libsumo`` call,
  and a variable subscription (VAR_POSITION) read through ``getAllSubscriptionResults``.

Subscriptions also cost inside ``simulationStep()``: that part is timed separately by
stepping the simulation in alternating blocks with and without them.

    .venv/bin/python benchmarks/libsumo_paths.py [MAP] [ROUNDS]
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable

import libsumo
import libsumo._libsumo as raw
import numpy as np
from libsumo import constants as tc

import maps
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.world import PursuitWorld


def per_call_us(fns: dict[str, Callable[[], object]], rounds: int, block: int = 200) -> dict:
    """Median (and min, max over rounds) microseconds per call of each function, timed in
    alternating blocks."""
    out: dict[str, list[float]] = {k: [] for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(block):
                fn()
            out[name].append((time.perf_counter() - t0) / block * 1e6)
    return out


def main() -> None:
    map_name = sys.argv[1] if len(sys.argv) > 1 else "grid3x3"
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    path, n_bg, name = maps.resolve(map_name)
    net = RoadNetwork.from_file(path)
    world = PursuitWorld(net, Scenario.parse("P6-E3"), SimConfig(), n_background=n_bg or 0)
    world.reset(seed=0)
    lane_ids = world._count_ids
    edge_ids = sorted({libsumo.lane.getEdgeID(x) for x in lane_ids})
    bg = world._bg_sorted
    junctions = [j for j in libsumo.junction.getIDList() if not j.startswith(":")]
    print(f"{name}: {len(lane_ids)} counted lanes (normal and internal), {len(edge_ids)} edges "
          f"(normal and internal), {len(bg)} background vehicles, {len(junctions)} junctions; "
          f"load {os.getloadavg()[0]:.2f}")  # fmt: skip

    wrap_lane = libsumo.lane.getLastStepVehicleNumber
    raw_lane = raw.lane_getLastStepVehicleNumber
    raw_edge = raw.edge_getLastStepVehicleNumber
    wrap_pos = libsumo.vehicle.getPosition
    raw_pos = raw.vehicle_getPosition

    fns = {
        "lane counts: wrapper getter per lane": lambda: list(map(wrap_lane, lane_ids)),
        "lane counts: raw _libsumo getter per lane": lambda: list(map(raw_lane, lane_ids)),
        "lane counts: raw getter per edge": lambda: list(map(raw_edge, edge_ids)),
        "bg positions: wrapper getPosition": lambda: list(map(wrap_pos, bg)),
        "bg positions: raw _libsumo getPosition": lambda: list(map(raw_pos, bg)),
    }
    # subscriptions: what reading them back costs (their cost inside the step: below)
    for x in lane_ids:
        libsumo.lane.subscribe(x, (tc.LAST_STEP_VEHICLE_NUMBER,))
    libsumo.simulationStep()
    fns["lane counts: lane subscriptions, read back"] = libsumo.lane.getAllSubscriptionResults
    rows = per_call_us(fns, rounds)
    for x in lane_ids:
        libsumo.lane.unsubscribe(x)
    for j in junctions:
        libsumo.junction.subscribeContext(j, tc.CMD_GET_VEHICLE_VARIABLE, 60.0, (tc.VAR_LANE_ID,))
    libsumo.simulationStep()
    rows.update(
        per_call_us(
            {
                "lane counts: junction context subscriptions, read back": (
                    libsumo.junction.getAllContextSubscriptionResults
                )
            },
            rounds,
        )  # fmt: skip
    )
    for j in junctions:
        libsumo.junction.unsubscribeContext(j, tc.CMD_GET_VEHICLE_VARIABLE, 60.0)
    for v in bg:
        libsumo.vehicle.subscribe(v, (tc.VAR_POSITION,))
    libsumo.simulationStep()
    rows.update(
        per_call_us(
            {
                "bg positions: vehicle subscriptions, read back": (
                    libsumo.vehicle.getAllSubscriptionResults
                )
            },
            rounds,
        )  # fmt: skip
    )
    for v in bg:
        libsumo.vehicle.unsubscribe(v)

    # the part of a subscription's cost inside simulationStep(): blocks of steps with
    # and without each subscription set, alternating
    def subscribe(kind: str, on: bool) -> None:
        if kind == "lane":
            for x in lane_ids:
                if on:
                    libsumo.lane.subscribe(x, (tc.LAST_STEP_VEHICLE_NUMBER,))
                else:
                    libsumo.lane.unsubscribe(x)
        elif kind == "junction":
            for j in junctions:
                if on:
                    libsumo.junction.subscribeContext(
                        j, tc.CMD_GET_VEHICLE_VARIABLE, 60.0, (tc.VAR_LANE_ID,)
                    )
                else:
                    libsumo.junction.unsubscribeContext(j, tc.CMD_GET_VEHICLE_VARIABLE, 60.0)
        else:
            for v in bg:
                try:
                    if on:
                        libsumo.vehicle.subscribe(v, (tc.VAR_POSITION,))
                    else:
                        libsumo.vehicle.unsubscribe(v)
                except libsumo.TraCIException:
                    pass

    in_step: dict[str, list[float]] = {}
    for kind in ("lane", "junction", "vehicle"):
        extra = []
        for _ in range(rounds):
            times = {}
            for on in (False, True):
                subscribe(kind, on)
                t0 = time.perf_counter()
                for _ in range(30):
                    libsumo.simulationStep()
                    world._maintain_background()
                times[on] = (time.perf_counter() - t0) / 30 * 1e6
                subscribe(kind, False)
            extra.append(times[True] - times[False])
        in_step[kind] = extra
    world.close()
    print(f"{'path':58s} {'us/step median':>15s} {'min':>8s} {'max':>8s}")
    for k, v in rows.items():
        print(f"{k:58s} {statistics.median(v):15.1f} {min(v):8.1f} {max(v):8.1f}")
    for kind, v in in_step.items():
        label = f"{kind} subscriptions: extra cost inside simulationStep()"
        print(f"{label:58s} {statistics.median(v):15.1f} {min(v):8.1f} {max(v):8.1f}")
    print(f"load {os.getloadavg()[0]:.2f}; {rounds} rounds")
    _ = np  # numpy is imported for the world's sake


if __name__ == "__main__":
    main()
