"""The batch Step encoder against protobuf's, per frame (issue 17, item 3).

Plays greedy grid3x3 P6-E3 episodes at detail ``agents`` (seeds 3 and 4), then in
alternating rounds encodes all their frames with protobuf one by one
(``recorders.step_batch.reference_step``: the writer's former path, dicts built into a
``Step`` and serialized) and with ``encode_batch`` (the numpy path of ``encode_steps``)
in batches of 1, 64, 256 and the whole episode. Every batch's bytes are first checked
against protobuf's. Prints the median and range of microseconds per frame over the
rounds.

    .venv/bin/python benchmarks/step_batch_check.py [ROUNDS]
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable

import maps
from pepcrl_tools.agents.heuristics import make_heuristic
from pepcrl_tools.runner import run_episode
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.world import PursuitWorld
from recorders.step_batch import encode_batch, reference_step


def _episodes() -> list[list]:
    path, n_bg, _ = maps.resolve("grid3x3")
    sc = Scenario.parse("P6-E3")
    net = RoadNetwork.from_file(path)
    world = PursuitWorld(net, sc, SimConfig(detail="agents"), n_background=n_bg or 0)
    out = []
    try:
        for seed in (3, 4):
            frames: list = []
            policy = make_heuristic("greedy", net, sc, seed)
            run_episode(world, policy, seed, on_step=lambda f, _d, keep=frames: keep.append(f))
            out.append(frames)
    finally:
        world.close()
    return out


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    episodes = _episodes()
    n_frames = sum(len(e) for e in episodes)

    def batched(size: int | None) -> Callable[[], None]:
        def run() -> None:
            for ep, frames in enumerate(episodes):
                k = size or len(frames)
                for i in range(0, len(frames), k):
                    encode_batch(frames[i : i + k], ep)

        return run

    def upb() -> None:
        for ep, frames in enumerate(episodes):
            for f in frames:
                reference_step(f, ep)

    for ep, frames in enumerate(episodes):
        for size in (1, 64, 256, len(frames)):
            for i in range(0, len(frames), size):
                got = encode_batch(frames[i : i + size], ep)
                want = [reference_step(f, ep) for f in frames[i : i + size]]
                assert got == want, f"episode {ep}, batch {size} at frame {i}: bytes differ"
    print(f"{n_frames} frames of {len(episodes)} episodes: batch bytes equal protobuf's")
    modes = {"protobuf, one by one": upb, "batch 1": batched(1), "batch 64": batched(64),
             "batch 256": batched(256), "batch = episode": batched(None)}  # fmt: skip
    us: dict[str, list[float]] = {m: [] for m in modes}
    for r in range(rounds):
        order = list(modes) if r % 2 == 0 else list(modes)[::-1]
        for name in order:
            t0 = time.perf_counter()
            modes[name]()
            us[name].append((time.perf_counter() - t0) / n_frames * 1e6)
    ref = statistics.median(us["protobuf, one by one"])
    for name, v in us.items():
        med = statistics.median(v)
        print(f"{name:22s} {med:7.2f} us/frame (min {min(v):.2f}, max {max(v):.2f}); "
              f"{med / ref:.2f}x protobuf's")  # fmt: skip
    print(f"{rounds} rounds, load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
