"""The compiled step codec against the Python path, per frame (issue 17, line 2).

256 made-up frames of grid3x3's size (P6-E3, 176 lanes; at ``full`` 240 background
positions): the compiled codec's ``append`` for each frame, into one episode's records,
against the Python path's ``Step`` batch encoding (``step_batch.encode_steps``) plus one
encoded ``Background`` a frame. Both give the MCAP message records' payloads the log
holds (the codec also frames them as records); the figure is the best of ``ROUNDS``
rounds, in us a frame. Frames here are hot in the cache: in a recorded episode each is
encoded right after the world made it (the codec) or up to 256 steps later (Python).

    .venv/bin/python benchmarks/stepcodec_check.py [ROUNDS]
"""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np

from pepcrl_tools.testing.frames import synthetic_frames
from recorders import stepcodec
from recorders.schema import encode_background
from recorders.step_batch import encode_steps


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    lib = stepcodec.library()
    if lib is None:
        sys.exit(f"the step codec cannot be had: {stepcodec.status()}")
    frames = list(synthetic_frames(n_pursuers=6, n_evaders=3, n_lanes=176, steps=255,
                                   n_background=240, seed=1))  # fmt: skip
    rows = np.empty(3 * 3 * len(frames), np.uint64)
    for detail in ("agents", "full"):
        fr = frames if detail == "full" else [
            dataclasses.replace(f, background_xy=None) for f in frames
        ]  # fmt: skip
        compiled = python = float("inf")
        for _ in range(rounds):
            buf, n, seqs = bytearray(), 0, np.zeros(3, np.int64)
            t = time.perf_counter()
            for f in fr:
                n, _part, _full = lib.append(buf, rows, n, f, 0, 1, 0, (2, 3, 4), seqs, None,
                                             stepcodec.capture_tail, 1 << 40)  # fmt: skip
            compiled = min(compiled, time.perf_counter() - t)
            t = time.perf_counter()
            encode_steps(fr, 1)
            if detail == "full":
                [encode_background(1, f.step, f.background_xy) for f in fr]
            python = min(python, time.perf_counter() - t)
        k = len(fr)
        print(f"{detail:6s}: compiled codec {compiled / k * 1e6:5.2f} us a frame, Python path "
              f"{python / k * 1e6:5.2f} ({python / compiled:.1f}x), best of {rounds} rounds "
              f"of {k} frames")  # fmt: skip


if __name__ == "__main__":
    main()
