"""The episode writer's drain without its encoding: one ``add_message`` per message
against one ``add_batch`` per drain (issue 17, item 3).

Plays greedy grid3x3 P6-E3 episodes (seeds 3 and 4) at detail ``agents``, encodes
their first 256 frames' ``Step`` messages once, then in alternating rounds hands those
messages to a fresh log (1 GiB chunks, so no chunk closes) both ways: message by message
through ``LogWriter._write_bytes`` (the drain before ``add_batch``) and through
``EpisodeWriter._drain`` with its encoder replaced by the stored bytes. Both logs'
bytes are checked equal. Prints the median and range of microseconds per frame.

    .venv/bin/python benchmarks/drain_check.py [ROUNDS]
"""

from __future__ import annotations

import io
import statistics
import sys
import time
from collections.abc import Callable

import recorders.episode_writer as ew
from recorders.step_batch import encode_batch
from recorders.writer import LogWriter

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from step_batch_check import _episodes  # noqa: E402

META = {"run_id": "r", "episode_id": 0, "seed": 3, "map_name": "grid3x3", "map_sha256": "-",
        "scenario": "P6-E3", "algo": "greedy", "kind": "eval", "sim_config": {}}  # fmt: skip


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    frames = [f for ep in _episodes() for f in ep][:256]
    steps = encode_batch(frames, 0)
    ew.encode_steps = lambda fr, i: steps  # type: ignore[assignment]

    pending = [(f, None, None, None, None) for f in frames]

    def by_message() -> tuple[float, bytes]:
        buf = io.BytesIO()
        log = LogWriter(buf, run_id="r", chunk_size=1 << 30, wall_times=False)
        ep = log.begin_episode(META)
        t0 = time.perf_counter()
        # EpisodeWriter._drain's loop before add_batch (commit 1b2d4b4's), as it was
        for (frame, q, a, f, extra), data in zip(pending, steps, strict=True):
            step = int(frame.step)
            clock = ep._clock0 + step
            log._write_bytes("/episode/step", data, clock)
            if frame.background_xy is not None:
                raise AssertionError("detail agents: no background positions")
            if q is not None or a is not None or f is not None or extra is not None:
                raise AssertionError("greedy: no policy outputs")
        dt = time.perf_counter() - t0
        log.close()
        return dt, buf.getvalue()

    def batched() -> tuple[float, bytes]:
        buf = io.BytesIO()
        log = LogWriter(buf, run_id="r", chunk_size=1 << 30, wall_times=False)
        ep = log.begin_episode(META)
        ep._pending = list(pending)
        t0 = time.perf_counter()
        ep._drain()
        dt = time.perf_counter() - t0
        log.close()
        return dt, buf.getvalue()

    assert by_message()[1] == batched()[1], "the two drains wrote different bytes"
    ways: dict[str, Callable[[], tuple[float, bytes]]] = {
        "add_message per message": by_message,
        "add_batch per drain": batched,
    }
    out: dict[str, list[float]] = {k: [] for k in ways}
    for _ in range(rounds):
        for name, fn in ways.items():
            out[name].append(min(fn()[0] for _ in range(10)) / len(frames) * 1e6)
    print(f"{len(frames)} frames: both drains write the same bytes")
    base = statistics.median(out["add_message per message"])
    for name, vals in out.items():
        med = statistics.median(vals)
        print(f"{name:26s} {med:6.2f} us/frame (min {min(vals):.2f}, max {max(vals):.2f}); "
              f"{med / base:.2f}x")  # fmt: skip
    print(f"{rounds} rounds of the best of 10")


if __name__ == "__main__":
    main()
