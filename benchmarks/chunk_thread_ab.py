"""Does compressing chunks on a thread pay (issue 17, item 3)? Both ways in one run.

Plays greedy episodes on one map at detail ``full`` and records each to a run folder,
``recorders.mcap_writer.ASYNC_CHUNKS`` on for half of them and off for the other half,
alternating which goes first per pair of episodes (same seed in both of a pair). Prints
per mode the median time the stepping thread spends inside the writer per step
(``write_step``, ``begin_episode``, ``end``: where a chunk compressed on the thread is
waited for) and the median episode wall time; the load average beside.

    .venv/bin/python benchmarks/chunk_thread_ab.py [EPISODE_PAIRS] [MAP]
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import maps
import recorders.mcap_writer as mw
from pepcrl_tools.agents.heuristics import make_heuristic
from pepcrl_tools.runner import run_episode
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.world import PursuitWorld
from recorders import RunWriter, map_sha256


class _Timed:
    def __init__(self, ep: Any) -> None:
        self.ep, self.seconds = ep, 0.0

    def write_step(self, frame: Any, *args: Any, **kwargs: Any) -> None:
        t = time.perf_counter()
        self.ep.write_step(frame, *args, **kwargs)
        self.seconds += time.perf_counter() - t


def main() -> None:
    pairs = int(sys.argv[1]) if len(sys.argv) > 1 else 10
    map_name = sys.argv[2] if len(sys.argv) > 2 else "grid3x3"
    path, n_bg, name = maps.resolve(map_name)
    net_xml = Path(path).read_bytes()
    net = RoadNetwork.from_bytes(net_xml, name=path)
    sc = Scenario.parse("P6-E3")
    config = SimConfig(max_steps=800)
    world = PursuitWorld(net, sc, config, n_background=n_bg)
    policy = make_heuristic("greedy", net, sc, 0)
    us: dict[bool, list[float]] = {True: [], False: []}
    wall: dict[bool, list[float]] = {True: [], False: []}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp, RunWriter(Path(tmp) / "r", manifest={},
                                                         net_xml=net_xml) as w:  # fmt: skip
        k = 0
        for pair in range(pairs):
            for on in (True, False) if pair % 2 == 0 else (False, True):
                mw.ASYNC_CHUNKS = on
                t0 = time.perf_counter()
                ep = w.begin_episode({"run_id": "r", "episode_id": k, "seed": pair,
                                      "map_name": name, "map_sha256": map_sha256(net_xml),
                                      "scenario": sc, "algo": "greedy", "kind": "eval",
                                      "sim_config": config})  # fmt: skip
                begin = time.perf_counter() - t0
                sink = _Timed(ep)
                summary = run_episode(world, policy, pair, sink=sink)
                t1 = time.perf_counter()
                ep.end(summary)
                end = time.perf_counter() - t1
                wall[on].append(time.perf_counter() - t0)
                us[on].append((sink.seconds + begin + end) / (summary.steps + 1) * 1e6)
                k += 1
    world.close()
    mw.ASYNC_CHUNKS = True
    for on in (True, False):
        print(f"chunks compressed {'on a thread' if on else 'inline     '}: writer "
              f"{statistics.median(us[on]):.1f} us/step (min {min(us[on]):.1f}, max "
              f"{max(us[on]):.1f}), episode {statistics.median(wall[on]):.3f} s (median of "
              f"{len(us[on])})")  # fmt: skip
    print(f"load {load0:.2f} -> {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
