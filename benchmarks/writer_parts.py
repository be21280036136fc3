"""Where the recorded pass of ``bench record`` spends its writer time, in situ (issue 17,
line 2).

Runs ``bench record`` (grid3x3 P6-E3 greedy, recorded and baseline both at ``--detail``
(default ``agents``), ``--episodes`` episodes) with the writer's parts each wrapped in a
``perf_counter`` pair, and prints microseconds per recorded frame for each, on the
stepping thread: the compiled codec's records (or, with ``PEPCRL_FASTPATH=off``, the
batch ``Step`` encoding and the MCAP message writes), their hand-over to the MCAP
writer, the rest of ``write_step`` and of the drains, and what every episode's ``end``
costs once (its chunk's compression and index, written before ``end`` returns, and any
wait for the writer's thread), and ``begin_episode`` (its meta chunk). The parts' sum is
set beside ``bench record``'s own writer time; the wrappers add about a microsecond a
call, and the codec is called once a frame. Then the time the writer's thread spent
beside it: chunks that filled mid-episode (zstd, CRC, writes) and the fsyncs after each
episode's end.

    .venv/bin/python benchmarks/writer_parts.py [--episodes 20] [--keep-frames] [--detail full]

``--keep-frames`` keeps each drained batch's frames (the Python path's) alive until its
episode ends, so they are freed outside the writer's timing.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Callable
from typing import Any

import recorders.episode_writer as ew
import recorders.mcap_writer as mw
import recorders.writer as wr
from pepcrl_tools.bench.record import run
from recorders import stepcodec

_ACC: dict[str, float] = {}
_STACKS = threading.local()
"""Per thread, the wrapped parts the current call is inside (outermost first)."""


def _wrap(owner: Any, name: str, label: str) -> None:
    f: Callable[..., Any] = getattr(owner, name)

    def timed(*a: Any, **k: Any) -> Any:
        stack = _STACKS.__dict__.setdefault("parts", [])
        key = f"{label} in {stack[-1]}" if stack else label
        if threading.current_thread() is not threading.main_thread():
            key = f"thread: {key}"
        stack.append(label)
        t0 = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            _ACC[key] = _ACC.get(key, 0.0) + time.perf_counter() - t0
            stack.pop()

    setattr(owner, name, timed)


class _TimedCodec:
    """The compiled step codec, its ``records`` calls timed as a part."""

    def __init__(self, lib: Any) -> None:
        self.lib = lib
        _wrap(self, "append", "compiled records")

    def append(self, *a: Any) -> Any:
        return self.lib.append(*a)


PARTS = (
    (ew.EpisodeWriter, "write_step", "write_step"),
    (ew.EpisodeWriter, "_drain", "drain"),
    (ew, "encode_steps", "Step encoding"),
    (wr.LogWriter, "_write_bytes", "MCAP message writes"),
    (ew.EpisodeWriter, "_hand_over", "hand-over"),
    (mw.McapWriter, "add_records", "MCAP books"),
    (ew.EpisodeWriter, "end", "end"),
    (mw.McapWriter, "_write_chunk", "chunk close"),
    (mw.McapWriter, "wait", "wait"),
    (mw.zstandard, "compress", "zstd compression"),
    (mw, "fsync", "fsync"),
    (wr.LogWriter, "begin_episode", "begin_episode"),
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--keep-frames", action="store_true")
    ap.add_argument("--detail", choices=("agents", "full"), default="agents")
    args = ap.parse_args()
    for owner, name, label in PARTS:
        _wrap(owner, name, label)
    lib = stepcodec.library()
    if lib is not None:
        codec = _TimedCodec(lib)
        stepcodec.library = lambda: codec  # type: ignore[assignment]
    if args.keep_frames:
        _keep_frames()
    b = run(
        episodes=args.episodes, encodings=False, detail=args.detail, baseline_detail=args.detail
    )
    per = {k: v / b.frames * 1e6 for k, v in _ACC.items()}

    def g(*keys: str) -> float:
        return sum(per.get(k, 0.0) for k in keys)

    def inside(part: str) -> float:  # (every wrapped part directly inside `part`)
        return sum(v for k, v in per.items() if k.endswith(f" in {part}") and "thread" not in k)

    drains = ("drain in write_step", "drain in end")
    rows = {
        "Step records (compiled codec)": g("compiled records in write_step"),
        "their hand-over to the MCAP writer": g("hand-over in drain", "hand-over in write_step")
        - g("chunk close in MCAP books"),
        "Step encoding (Python path)": g("Step encoding in drain"),
        "MCAP message writes (Python)": g("MCAP message writes in drain"),
        "drain, the rest": g(*drains) - inside("drain"),
        "write_step, the rest": g("write_step") - inside("write_step"),
        "end: chunk close": g("chunk close in end"),
        "end: wait for the thread": g("wait in end"),
        "end, the rest": g("end") - inside("end"),
        "begin_episode": g("begin_episode"),
    }
    thread = {
        "chunks closed mid-episode": g("thread: chunk close"),
        "  of which zstd": g("thread: zstd compression in chunk close"),
        "fsyncs": g("thread: fsync"),
    }
    writer = b.writer_seconds / b.frames * 1e6
    print(f"bench record, {args.episodes} episodes at detail {args.detail}, {b.frames} frames "
          f"(step codec: {stepcodec.status()}): overhead {b.overhead_pct:+.2f} % "
          f"(median over episodes {b.median_overhead_pct:+.2f} %); "
          f"plain {b.plain_seconds / b.frames * 1e6:.0f} us a frame (resets included)")  # fmt: skip
    print("us per recorded frame on the stepping thread (the wrappers' own cost included):")
    for k, v in rows.items():
        print(f"  {k:32s} {v:6.2f}")
    print(f"  {'sum of the parts':32s} {sum(rows.values()):6.2f}")
    print(f"  {'writer, as bench record times it':32s} {writer:6.2f}")
    print("us per recorded frame on the writer's thread (beside the stepping one):")
    for k, v in thread.items():
        print(f"  {k:32s} {v:6.2f}")


def _keep_frames() -> None:
    """Each drain's frames stay referenced until ``run_episode`` returns."""
    import pepcrl_tools.runner as runner

    kept: list[Any] = []
    drain = ew.EpisodeWriter._drain

    def keeping(self: Any) -> None:
        kept.append(self._pending)
        drain(self)

    play = runner.run_episode

    def run_episode(*a: Any, **k: Any) -> Any:
        try:
            return play(*a, **k)
        finally:
            kept.clear()

    ew.EpisodeWriter._drain = keeping  # type: ignore[method-assign]
    runner.run_episode = run_episode  # type: ignore[assignment]


if __name__ == "__main__":
    main()
