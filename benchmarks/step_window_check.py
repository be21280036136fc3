"""Would a helper thread that works only while SUMO steps take the log's encoding off the
stepping thread? (issue 17, item 3.)

``simulationStep()`` gives up the GIL (``benchmarks/libsumo_gil.py``), so work handed to
a second thread just before each step could run beside it with no GIL contention, and
the step would wait for it only at its end. This times what that hand-off costs, on
grid3x3 P6-E3 at detail ``agents`` (300 steps, every pursuer straight, its nearest
evader as target), in alternating rounds:

* ``none``: plain world steps;
* ``sync 30us``: 30 us of Python work (about the writer's per-frame cost) on the
  stepping thread before each step;
* ``handoff noop``: an empty job handed to the helper before each step and waited for
  after it (one queue round trip per step);
* ``handoff 30us``: the 30 us job on the helper, beside the step.

Also the bare round trip of two ``queue.SimpleQueue``s between two threads. If the
round trip costs more than the work it moves, the window does not pay.

    .venv/bin/python benchmarks/step_window_check.py [ROUNDS]
"""

from __future__ import annotations

import queue
import statistics
import sys
import threading
import time
from collections.abc import Callable

import libsumo
import numpy as np

import maps
from pepcrl_tools.agents.heuristics import nearest_targets
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.world import PursuitWorld


def busy(us: float) -> Callable[[], None]:
    def job() -> None:
        end = time.perf_counter() + us * 1e-6
        while time.perf_counter() < end:
            pass

    return job


class Helper:
    """One thread that runs a job handed over before a step; waited for after it."""

    def __init__(self) -> None:
        self.todo: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self.done: queue.SimpleQueue[None] = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while (job := self.todo.get()) is not None:
            job()
            self.done.put(None)

    def close(self) -> None:
        self.todo.put(None)
        self.thread.join()


def round_trip_us(helper: Helper, n: int = 2000) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        helper.todo.put(lambda: None)
        helper.done.get()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    path, n_bg, _ = maps.resolve("grid3x3")
    sc = Scenario.parse("P6-E3")
    world = PursuitWorld(
        RoadNetwork.from_file(path), sc, SimConfig(detail="agents"), n_background=n_bg or 0
    )
    straight = np.ones(sc.n_pursuers, np.int64)
    helper = Helper()
    raw_step = libsumo.simulationStep
    job30 = busy(30)
    modes = ("none", "sync 30us", "handoff noop", "handoff 30us")
    us: dict[str, list[float]] = {m: [] for m in modes}
    trips: list[float] = []
    try:
        for r in range(rounds):
            trips.append(round_trip_us(helper))
            order = modes if r % 2 == 0 else modes[::-1]
            for mode in order:
                job: Callable[[], None] | None = None
                if mode.startswith("handoff"):
                    job = job30 if mode.endswith("30us") else (lambda: None)

                    def stepped(_t: float = 0.0, job: Callable[[], None] = job) -> None:
                        helper.todo.put(job)
                        try:
                            raw_step()
                        finally:
                            helper.done.get()

                    libsumo.simulationStep = stepped
                frame = world.reset(seed=r)
                n, t0 = 0, time.perf_counter()
                try:
                    for _ in range(300):
                        targets = nearest_targets(frame)
                        if mode == "sync 30us":
                            job30()
                        frame = world.step(straight, targets)
                        n += 1
                        if frame.terminated or frame.truncated:
                            break
                finally:
                    libsumo.simulationStep = raw_step
                us[mode].append((time.perf_counter() - t0) / n * 1e6)
    finally:
        libsumo.simulationStep = raw_step
        helper.close()
        world.close()
    print(f"queue round trip between two threads: median {statistics.median(trips):.1f} us "
          f"(min {min(trips):.1f}, max {max(trips):.1f})")  # fmt: skip
    base = statistics.median(us["none"])
    for mode in modes:
        v = us[mode]
        med = statistics.median(v)
        print(f"{mode:14s} {med:7.1f} us/step (min {min(v):.1f}, max {max(v):.1f}); "
              f"{med - base:+7.1f} us against none, over {rounds} rounds")  # fmt: skip


if __name__ == "__main__":
    main()
