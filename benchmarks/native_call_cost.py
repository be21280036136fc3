"""What two compiled calls of the hot path cost, by the clock and by callgrind (issue 17).

``change-target``: the background vehicles' ``changeTarget`` (SUMO's rerouting, through
``sim.fastpath``) in 300 steps of grid3x3 P6-E3 at detail ``agents`` (the
``bench env`` drive): the median microseconds of the first call after each SUMO step and
of the later ones. With ``--callgrind`` the same run is repeated under valgrind,
counting only inside ``libsumo::Vehicle::changeTarget``: the instructions a call and the
functions that take them (inclusive).

``codec``: the compiled step codec's ``append`` (``recorders.stepcodec``) in two recorded
greedy episodes of 150 steps, under callgrind: the instructions a frame and the
functions that take them.

    .venv/bin/python benchmarks/native_call_cost.py change-target [--callgrind]
    .venv/bin/python benchmarks/native_call_cost.py codec

callgrind needs valgrind; a run takes a minute or two of one core.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

TOGGLE = {"change-target": "*changeTarget*", "codec": "*py_append*"}


def _change_target(steps: int) -> int:
    from pepcrl_tools.bench.env import play_timed, timing_world

    world, _, _ = timing_world("grid3x3", "P6-E3", "agents")
    frame = world.reset(seed=0)
    fast = world._fast
    if fast is None:
        sys.exit("native_call_cost: the compiled reads are off")
    call = fast.change_target
    log: list[tuple[int, float]] = []

    def timed(vehicle: str, edge: str, row: int) -> bool:
        t = time.perf_counter()
        ok = call(vehicle, edge, row)
        log.append((world._step, time.perf_counter() - t))
        return ok

    fast.change_target = timed  # type: ignore[method-assign]
    play_timed(world, frame, steps)
    world.close()
    first: dict[int, float] = {}
    later: list[float] = []
    for step, dt in log:
        if step in first:
            later.append(dt)
        else:
            first[step] = dt
    if not os.environ.get("PEPCRL_CG"):
        print(f"changeTarget, grid3x3 agents, {steps} steps: {len(log)} calls; the first after "
              f"a step {statistics.median(first.values()) * 1e6:.1f} us (median of "
              f"{len(first)}), the later ones {statistics.median(later) * 1e6:.1f} us "
              f"(median of {len(later)})")  # fmt: skip
    return len(log)


def _codec() -> int:
    from pepcrl_tools.bench.record import bench_setup
    from pepcrl_tools.runner import run_episode
    from recorders import RunWriter

    setup = bench_setup(detail="agents", max_steps=150)
    frames = 0
    with tempfile.TemporaryDirectory() as tmp:
        with RunWriter(Path(tmp) / "r", manifest={}, net_xml=setup.net_xml) as w:
            for k in range(2):
                ep = w.begin_episode(setup.meta(k, k))
                ep.end(run_episode(setup.world, setup.policy, k, sink=ep))
                frames += ep.frames
    setup.world.close()
    return frames


def _under_callgrind(what: str) -> None:
    if shutil.which("valgrind") is None:
        sys.exit("native_call_cost: valgrind is not on PATH")
    with tempfile.TemporaryDirectory(prefix="pepcrl-cg-") as tmp:
        out, calls = Path(tmp) / "cg.out", Path(tmp) / "calls"
        env = dict(os.environ, PEPCRL_CG=str(calls), PYTHONHASHSEED="0")
        subprocess.run(
            ["valgrind", "--tool=callgrind", "--collect-atstart=no",
             f"--toggle-collect={TOGGLE[what]}", f"--callgrind-out-file={out}",
             sys.executable, __file__, what],
            check=True, env=env, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        n = int(calls.read_text())
        text = subprocess.run(
            ["callgrind_annotate", "--inclusive=yes", str(out)],
            check=True, capture_output=True, text=True,
        ).stdout  # fmt: skip
    total = int(re.search(r"^([\d,]+) .*PROGRAM TOTALS", text, re.M)[1].replace(",", ""))  # type: ignore[index]
    unit = "call" if what == "change-target" else "frame"
    print(f"{what} under callgrind: {total:,} instructions over {n} {unit}s, "
          f"{total / max(n, 1):,.0f} a {unit}; inclusive, by function:")  # fmt: skip
    rows = [ln for ln in text.splitlines() if re.match(r"^\s*[\d,]+ \(\s*[\d.]+%\)", ln)]
    inner = [ln for ln in rows if float(re.search(r"\(\s*([\d.]+)%\)", ln)[1]) < 99.0]  # type: ignore[index]
    for ln in inner[:24]:  # (below the call itself and the interpreter frames around it)
        print("  " + ln[:150])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("what", choices=tuple(TOGGLE))
    ap.add_argument("--callgrind", action="store_true")
    args = ap.parse_args()
    inside = os.environ.get("PEPCRL_CG")
    if args.what == "codec" and not inside:
        _under_callgrind("codec")
        return
    if args.callgrind and not inside:
        _change_target(300)
        _under_callgrind("change-target")
        return
    run: Any = _change_target if args.what == "change-target" else _codec
    n = run(300) if args.what == "change-target" else run()
    if inside:
        Path(inside).write_text(str(n))


if __name__ == "__main__":
    main()
