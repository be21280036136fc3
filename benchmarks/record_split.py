"""Where does recording's overhead go? ``bench record`` with the world's step and reset
timed in each pass, and the garbage collections counted (issue 17, line 2).

Prints the overhead and the time inside the writer, then per pass (recorded, plain) the
milliseconds per episode spent in ``PursuitWorld.step`` and ``reset`` and the number of
collections. Session 13: both passes' step times agree to about 1 %, so the overhead is
the writer's own time.

    .venv/bin/python benchmarks/record_split.py [--freeze]   (--freeze: gc.freeze() first)
"""

from __future__ import annotations

import gc
import sys
import time
from typing import Any

import pepcrl_tools.runner as runner
from pepcrl_tools.bench.record import run
from pepcrl_tools.sim.world import PursuitWorld

_ACC = {"step": 0.0, "reset": 0.0}
_GCS = [0]


def _timed(name: str, fn: Any) -> Any:
    def wrapper(self: Any, *a: Any, **k: Any) -> Any:
        t = time.perf_counter()
        try:
            return fn(self, *a, **k)
        finally:
            _ACC[name] += time.perf_counter() - t

    return wrapper


def main() -> None:
    PursuitWorld.step = _timed("step", PursuitWorld.step)  # type: ignore[method-assign]
    PursuitWorld.reset = _timed("reset", PursuitWorld.reset)  # type: ignore[method-assign]
    gc.callbacks.append(lambda phase, info: _GCS.__setitem__(0, _GCS[0] + (phase == "start")))
    split = {p: {"step": 0.0, "reset": 0.0, "n": 0, "gc": 0} for p in ("recorded", "plain")}
    play = runner.run_episode

    def run_episode(world: Any, policy: Any, seed: int, sink: Any = None, **kw: Any) -> Any:
        _ACC["step"] = _ACC["reset"] = 0.0
        g0 = _GCS[0]
        summary = play(world, policy, seed, sink=sink, **kw)
        d = split["recorded" if sink is not None else "plain"]
        d["step"] += _ACC["step"]
        d["reset"] += _ACC["reset"]
        d["n"] += 1
        d["gc"] += _GCS[0] - g0
        return summary

    runner.run_episode = run_episode  # type: ignore[assignment]
    if "--freeze" in sys.argv:
        gc.freeze()
    b = run(episodes=20, encodings=False, detail="agents", baseline_detail="agents")
    us = b.writer_seconds / max(b.frames, 1) * 1e6
    print(f"overhead {b.overhead_pct:+.2f} % (median {b.median_overhead_pct:+.2f} %), writer "
          f"{us:.0f} us/step, {b.frames} frames")  # fmt: skip
    for name, d in split.items():
        n = max(int(d["n"]), 1)
        print(f"{name}: world.step {d['step'] / n * 1e3:.1f} ms/episode, reset "
              f"{d['reset'] / n * 1e3:.1f} ms/episode, {int(d['gc'])} collections")  # fmt: skip


if __name__ == "__main__":
    main()
