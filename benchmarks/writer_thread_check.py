"""Would encoding on a writer thread cut recording's overhead (issue 17, item 3)? Measured: no.

Runs ``bench record`` (grid3x3 P6-E3 greedy, 20 episodes, recorded and baseline both at
detail ``agents``) ``--runs`` times with the writer as it is, then as many times with its
64-frame batches encoded on one writer thread (every other call of the log waits for the
batch in flight, so the bytes are the same), at the default GIL switch interval and at
``--switch`` seconds. The patch is applied to this process only; the package is unchanged.

Why it cannot pay: libsumo releases the GIL inside every call, so the writer thread takes
it while the world is in SUMO and the world then waits to get it back (up to one switch
interval) after ``simulationStep`` and after each of its few hundred getter calls a step.
The time inside the writer halves; the episode gets slower.

    .venv/bin/python benchmarks/writer_thread_check.py [--runs 3] [--switch 0.0001]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import recorders.episode_writer as ew
import recorders.writer as wr
from pepcrl_tools.bench.record import run

_POOL = ThreadPoolExecutor(max_workers=1)
_SYNC: dict[str, Any] = {}


def _wait(log: Any) -> None:
    job: Future[None] | None = getattr(log, "_job", None)
    if job is not None:
        log._job = None
        job.result()


def _drain_on_thread(self: Any) -> None:
    _wait(self._log)
    pending, self._pending = self._pending, []

    def job() -> None:
        for frame, q, a, f, extra in pending:
            self._encode(frame, q, a, f, extra)

    self._log._job = _POOL.submit(job)


def _threaded(on: bool) -> None:
    """Patch the writer (on) or put it back (off)."""
    if not _SYNC:
        _SYNC["write_step"] = ew.EpisodeWriter.write_step
        _SYNC["_drain"] = ew.EpisodeWriter._drain
        for name in ("flush", "close", "begin_episode", "_learner_bytes", "tell"):
            _SYNC[name] = getattr(wr.LogWriter, name)
    if not on:
        ew.EpisodeWriter.write_step = _SYNC["write_step"]  # type: ignore[method-assign]
        ew.EpisodeWriter._drain = _SYNC["_drain"]  # type: ignore[method-assign]
        for name in ("flush", "close", "begin_episode", "_learner_bytes", "tell"):
            setattr(wr.LogWriter, name, _SYNC[name])
        return

    def write_step(self: Any, *args: Any, **kw: Any) -> None:
        batch = self._log.batch_frames
        self._log.batch_frames = 1 << 30  # keep the frame; drain below
        try:
            _SYNC["write_step"](self, *args, **kw)
        finally:
            self._log.batch_frames = batch
        if len(self._pending) >= batch:
            _drain_on_thread(self)

    def drain(self: Any) -> None:
        _wait(self._log)
        _SYNC["_drain"](self)

    ew.EpisodeWriter.write_step = write_step  # type: ignore[method-assign]
    ew.EpisodeWriter._drain = drain  # type: ignore[method-assign]
    for name in ("flush", "close", "begin_episode", "_learner_bytes", "tell"):

        def waiting(self: Any, *a: Any, _orig: Any = _SYNC[name], **k: Any) -> Any:
            _wait(self)
            return _orig(self, *a, **k)

        setattr(wr.LogWriter, name, waiting)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--switch", type=float, default=1e-4)
    args = ap.parse_args()
    default_switch = sys.getswitchinterval()
    cases = [("synchronous writer", False, default_switch),
             ("writer thread", True, default_switch),
             ("writer thread", True, args.switch)]  # fmt: skip
    for name, threaded, switch in cases:
        _threaded(threaded)
        sys.setswitchinterval(switch)
        totals = []
        for r in range(args.runs):
            b = run(episodes=args.episodes, encodings=False, detail="agents",
                    baseline_detail="agents")  # fmt: skip
            totals.append(b.overhead_pct)
            us = b.writer_seconds / max(b.frames, 1) * 1e6
            print(f"{name}, switch interval {switch * 1e3:g} ms, run {r + 1} (load "
                  f"{os.getloadavg()[0]:.2f}): overhead {b.overhead_pct:+.2f} % (median over "
                  f"episodes {b.median_overhead_pct:+.2f} %), writer {us:.0f} us/step",
                  flush=True)  # fmt: skip
        mid = statistics.median(totals)
        print(f"{name}, switch interval {switch * 1e3:g} ms: median {mid:+.2f} % "
              f"(min {min(totals):+.2f}, max {max(totals):+.2f})", flush=True)  # fmt: skip
    _threaded(False)
    sys.setswitchinterval(default_switch)


if __name__ == "__main__":
    main()
