"""The background-positions helper thread on and off, in one process (see README.md).

Needs experiments/positions-thread/positions-thread.patch applied to the code on
PYTHONPATH. Plays grid3x3 (or argv[1]) P6-E3 at detail full, every pursuer driving
straight, 6 episodes of 12 blocks of 25 steps; blocks alternate the helper thread on
(``Reads.positions_start`` as the patch has it) and off (a no-op, so ``positions()``
reads on the stepping thread). Prints the median microseconds per step of each, the
median of the paired block ratios, and, with the helper on, the median time the stepping
thread spent in ``positions_wait``.
"""

import statistics
import sys
import time

import numpy as np

from pepcrl_tools.bench.env import timing_world
from pepcrl_tools.sim import fastpath

world, _, _ = timing_world(sys.argv[1] if len(sys.argv) > 1 else "grid3x3", "P6-E3", "full")
cls = fastpath.Reads
helper_start = cls.positions_start
helper_wait = cls.positions_wait
waits: list[float] = []


def timed_wait(self):  # type: ignore[no-untyped-def]
    t = time.perf_counter()
    out = helper_wait(self)
    waits.append(time.perf_counter() - t)
    return out


cls.positions_wait = timed_wait
res: dict[bool, list[float]] = {True: [], False: []}
acts, tg = np.ones(6, np.int64), np.zeros(6, np.int64)
for ep in range(6):
    frame = world.reset(seed=ep)
    for block in range(12):
        on = (block + ep) % 2 == 0
        cls.positions_start = helper_start if on else (lambda self: None)
        t0 = time.perf_counter()
        for _ in range(25):
            frame = world.step(acts, tg)
            if frame.terminated or frame.truncated:
                break
        res[on].append((time.perf_counter() - t0) / 25)
for on in (False, True):
    label = "helper on " if on else "helper off"
    print(label, f"median {statistics.median(res[on]) * 1e6:.1f} us/step")
ratios = [a / b for a, b in zip(res[True], res[False], strict=False)]
print(f"on/off median of paired blocks {statistics.median(ratios):.4f}")
print(f"stepping thread's wait in positions_wait: median {statistics.median(waits) * 1e6:.1f} us")
