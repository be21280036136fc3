"""What recording costs a step, paired within one episode (issue 17, line 2).

``bench record`` times whole episodes, recorded and not, one after the other; on this
machine two plays of the same seeded episode a second apart differ by 5 to 15 %, so its
3-run median moves by more than the effect. Here each greedy episode (grid3x3 P6-E3,
``--detail``, default ``agents``) is played once, its steps cut into blocks of 25, and
every other block is recorded: its frames go to an open episode of a ``RunWriter``
through the runner's own hand-over (``runner.write_frame``), the other blocks' frames go
nowhere. Adjacent blocks run the same world a moment apart, so each (recorded,
unrecorded) pair's difference in time per step is the writer's cost with little of the
machine's drift in it; but two blocks are different stretches of the episode (other
captures, re-routes and policy work), so pairs still spread by about a sixth of a step,
and the interval is what to read. Which block of a pair comes first alternates between
episodes. The episode's ``begin_episode`` and ``end`` (its last chunk compressed and
written) are timed on their own.

Prints the median time per step of each kind of block, the paired difference (mean with
its 95 % t-interval, and median) in microseconds and in % of the unrecorded block, the
per-episode calls' time, and an estimate for a fully recorded episode: the paired mean
plus the per-episode calls spread over the episode's steps (if they cost the same
whatever was written) or over the frames written (if they grew with it). A writer that
slows the block after it (its memory traffic, its thread) shows up as a smaller
difference, not a larger one.

    .venv/bin/python benchmarks/record_blocks.py [--episodes 40] [--detail agents]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.stats import mean_interval
from pepcrl_tools.bench.record import bench_setup
from pepcrl_tools.runner import write_frame
from recorders import RunWriter

BLOCK = 25


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--detail", default="agents", choices=("agents", "full"))
    args = ap.parse_args()
    setup = bench_setup(detail=args.detail)
    world, policy, config = setup.world, setup.policy, setup.config
    on_us: list[float] = []
    off_us: list[float] = []
    diff_us: list[float] = []
    diff_pct: list[float] = []
    fixed_s = 0.0
    written = stepped = 0
    with tempfile.TemporaryDirectory(prefix="pepcrl-record-blocks-") as tmp:
        manifest = {"bench": "record_blocks", "sim_config": config.to_dict()}
        with RunWriter(Path(tmp) / "run", manifest=manifest, net_xml=setup.net_xml) as w:
            for k in range(-1, args.episodes):  # (episode -1 warms up, untimed)
                seed = max(k, 0)
                frame = world.reset(seed=seed)
                policy.reset(seed)
                t = time.perf_counter()
                ep = w.begin_episode(setup.meta(k + 1, seed))
                begin = time.perf_counter() - t
                pair: dict[bool, float] = {}
                block = 0
                over = False
                while not over:
                    recorded = (block + k) % 2 == 0
                    steps = 0
                    t = time.perf_counter()
                    while steps < BLOCK:
                        decision = policy.act(frame)
                        if recorded:
                            write_frame(ep, frame, decision)
                        frame = world.step(decision.actions, decision.targets)
                        steps += 1
                        if frame.terminated or frame.truncated:
                            over = True
                            break
                    dt = (time.perf_counter() - t) / steps * 1e6
                    block += 1
                    if steps < BLOCK:
                        break  # (a short last block is not paired)
                    pair[recorded] = dt
                    if len(pair) == 2:
                        if k >= 0:
                            on_us.append(pair[True])
                            off_us.append(pair[False])
                            diff_us.append(pair[True] - pair[False])
                            diff_pct.append((pair[True] - pair[False]) / pair[False] * 100)
                        pair = {}
                t = time.perf_counter()
                ep.end(world.summary())
                if k >= 0:
                    fixed_s += begin + time.perf_counter() - t
                    written += ep.frames
                    stepped += world.frame.step
    world.close()
    step_us = statistics.median(off_us)
    mean_us, lo_us, hi_us = mean_interval(np.array(diff_us))
    mean_pct, lo_pct, hi_pct = mean_interval(np.array(diff_pct))
    fixed_ms = fixed_s / max(args.episodes, 1) * 1e3
    per_step, per_written = fixed_s / stepped * 1e6, fixed_s / max(written, 1) * 1e6
    print(f"grid3x3 P6-E3 greedy, detail {args.detail}: {args.episodes} episodes, "
          f"{len(diff_us)} pairs of {BLOCK}-step blocks, {written} frames written")  # fmt: skip
    print(f"  block, us per step: recorded {statistics.median(on_us):.1f}, "
          f"unrecorded {step_us:.1f} (medians)")  # fmt: skip
    print(f"  recorded - unrecorded: mean {mean_us:+.1f} us [{lo_us:+.1f}, {hi_us:+.1f}], "
          f"median {statistics.median(diff_us):+.1f} us a step")  # fmt: skip
    print(f"                         mean {mean_pct:+.2f} % [{lo_pct:+.2f}, {hi_pct:+.2f}], "
          f"median {statistics.median(diff_pct):+.2f} %")  # fmt: skip
    print(f"  begin_episode + end: {fixed_ms:.2f} ms an episode, {per_step:.1f} us per step "
          f"of it, {per_written:.1f} us per frame written")  # fmt: skip
    a, b = per_step / step_us * 100, per_written / step_us * 100
    print(f"  a fully recorded episode (resets left out): mean {mean_pct + a:+.2f} to "
          f"{mean_pct + b:+.2f} % [{lo_pct + a:+.2f}, {hi_pct + b:+.2f}]")  # fmt: skip


if __name__ == "__main__":
    main()
