"""Session 22: the writer's time a frame with the compiled codec encoding 1 or 32 frames
at a time (``experiments/codec-batch/batch.patch`` applied), paired over 40 greedy
grid3x3 P6-E3 episodes, each played with both settings in alternating order.

    git apply experiments/codec-batch/batch.patch
    .venv/bin/python experiments/codec-batch/batch_ab.py [agents|full]
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import maps
import recorders.episode_writer as ew
from pepcrl_tools.agents.heuristics import make_heuristic
from pepcrl_tools.runner import run_episode
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.world import PursuitWorld
from recorders import RunWriter, map_sha256, stepcodec


def main() -> None:
    if not hasattr(ew, "COMPILED_BATCH"):
        sys.exit("apply experiments/codec-batch/batch.patch first")
    net_file, n_bg, name = maps.resolve("grid3x3")
    xml = Path(net_file).read_bytes()
    net = RoadNetwork.from_bytes(xml, name=net_file)
    sc = Scenario.parse("P6-E3")
    cfg = SimConfig(detail=sys.argv[1] if len(sys.argv) > 1 else "agents")  # type: ignore[arg-type]
    world = PursuitWorld(net, sc, cfg, n_background=n_bg)
    pol = make_heuristic("greedy", net, sc, 0)
    stepcodec.library()
    sha = map_sha256(xml)
    acc = [0.0]

    class Sink:
        def __init__(self, ep: Any) -> None:
            self.ep = ep

        def write_step(self, frame: Any, *a: Any, **k: Any) -> None:
            t = time.perf_counter()
            self.ep.write_step(frame, *a, **k)
            acc[0] += time.perf_counter() - t

    res: dict[int, list[float]] = {1: [], 32: []}
    with tempfile.TemporaryDirectory() as tmp:
        with RunWriter(Path(tmp) / "r", manifest={}, net_xml=xml) as w:
            run_episode(world, pol, 0)
            for k in range(40):
                for b in (1, 32) if k % 2 == 0 else (32, 1):
                    ew.COMPILED_BATCH = b  # type: ignore[attr-defined]
                    acc[0] = 0.0
                    ep = w.begin_episode({"run_id": "r", "episode_id": 2 * k + (b == 32),
                                          "seed": k, "map_name": name, "map_sha256": sha,
                                          "scenario": sc, "algo": "greedy", "kind": "eval",
                                          "sim_config": cfg})  # fmt: skip
                    s = run_episode(world, pol, k, sink=Sink(ep))
                    t = time.perf_counter()
                    ep.end(s)
                    acc[0] += time.perf_counter() - t
                    res[b].append(acc[0] / ep.frames * 1e6)
    world.close()
    d = sorted(b - a for a, b in zip(res[1], res[32], strict=True))
    print(f"writer us/frame: batch 1 median {statistics.median(res[1]):.2f}, batch 32 median "
          f"{statistics.median(res[32]):.2f}; paired diff median {statistics.median(d):+.2f} "
          f"(q1 {d[len(d) // 4]:+.2f}, q3 {d[3 * len(d) // 4]:+.2f})")  # fmt: skip


if __name__ == "__main__":
    main()
