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

import recorders.episode_writer as ew
from pepcrl_tools.bench.record import TimedSink, bench_setup
from pepcrl_tools.runner import run_episode
from recorders import RunWriter


def main() -> None:
    if not hasattr(ew, "COMPILED_BATCH"):
        sys.exit("apply experiments/codec-batch/batch.patch first")
    setup = bench_setup(detail=sys.argv[1] if len(sys.argv) > 1 else "agents")
    world, pol = setup.world, setup.policy
    res: dict[int, list[float]] = {1: [], 32: []}
    with tempfile.TemporaryDirectory() as tmp:
        with RunWriter(Path(tmp) / "r", manifest={}, net_xml=setup.net_xml) as w:
            run_episode(world, pol, 0)
            for k in range(40):
                for b in (1, 32) if k % 2 == 0 else (32, 1):
                    ew.COMPILED_BATCH = b  # type: ignore[attr-defined]
                    ep = w.begin_episode(setup.meta(2 * k + (b == 32), k))
                    sink = TimedSink(ep)
                    s = run_episode(world, pol, k, sink=sink)
                    t = time.perf_counter()
                    ep.end(s)
                    res[b].append((sink.seconds + time.perf_counter() - t) / ep.frames * 1e6)
    world.close()
    d = sorted(b - a for a, b in zip(res[1], res[32], strict=True))
    print(f"writer us/frame: batch 1 median {statistics.median(res[1]):.2f}, batch 32 median "
          f"{statistics.median(res[32]):.2f}; paired diff median {statistics.median(d):+.2f} "
          f"(q1 {d[len(d) // 4]:+.2f}, q3 {d[3 * len(d) // 4]:+.2f})")  # fmt: skip


if __name__ == "__main__":
    main()
