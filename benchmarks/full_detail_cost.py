"""What detail ``full`` costs the world, paired within one simulation (issue 17, line 2).

Detail changes what the world reads, never what SUMO simulates, so one episode can be
stepped at ``agents`` and at ``full`` in alternating blocks of 25 steps: the same
vehicles, the same machine state a moment apart. grid3x3 (or argv[1]) P6-E3, every
pursuer driving straight with its nearest evader as target, 6 episodes of 16 blocks.
Prints the median microseconds per world step at each detail, the median of the paired
block differences, and how much of the difference is the background positions' read
itself (``observe.background_xy``, timed inside the ``full`` blocks): SUMO's
``Vehicle::getPosition`` once per background vehicle through the compiled reads (or the
bindings, with ``PEPCRL_FASTPATH=off``).

    .venv/bin/python benchmarks/full_detail_cost.py [MAP]
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
import time

from pepcrl_tools.bench.env import play_timed, timing_world
from pepcrl_tools.sim import fastpath, observe

BLOCK, BLOCKS, EPISODES = 25, 16, 6


def main() -> None:
    world, name, n_bg = timing_world(
        sys.argv[1] if len(sys.argv) > 1 else "grid3x3", "P6-E3", "full"
    )
    configs = {d: dataclasses.replace(world.config, detail=d) for d in ("agents", "full")}
    read = observe.background_xy
    inside = [0.0]

    def timed_read(w):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        out = read(w)
        inside[0] += time.perf_counter() - t
        return out

    observe.background_xy = timed_read
    per_step: dict[str, list[float]] = {"agents": [], "full": []}
    read_us: list[float] = []
    for ep in range(EPISODES):
        frame = world.reset(seed=ep)
        for block in range(BLOCKS):
            detail = ("agents", "full")[(block + ep) % 2]
            world.config = configs[detail]
            inside[0] = 0.0
            seconds, n = play_timed(world, frame, BLOCK)
            frame = world.frame
            if n < BLOCK:
                break
            per_step[detail].append(seconds / n * 1e6)
            if detail == "full":
                read_us.append(inside[0] / n * 1e6)
    pairs = [f - a for a, f in zip(per_step["agents"], per_step["full"], strict=False)]
    a, f = statistics.median(per_step["agents"]), statistics.median(per_step["full"])
    print(f"{name}, {n_bg} background vehicles, reads: {fastpath.status()}; us per world step, "
          f"median of {len(pairs)} paired blocks of {BLOCK} steps")  # fmt: skip
    print(f"  agents {a:8.1f}   full {f:8.1f}   full - agents {statistics.median(pairs):+7.1f} "
          f"({statistics.median(pairs) / a * 100:+.2f} % of agents)")  # fmt: skip
    print(
        f"  of which the positions' read (observe.background_xy) {statistics.median(read_us):7.1f}"
    )


if __name__ == "__main__":
    main()
