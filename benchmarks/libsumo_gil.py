"""Does ``libsumo.simulationStep()`` release the GIL? (issue 17, item 3: what a writer
thread could overlap with.)

After one world reset on a map, times ``STEPS`` bare ``simulation_step`` calls alone, a
pure-Python loop alone, and both together (the steps on a second thread). If the step
held the GIL the two together would take about the sum; if it releases it, about the
longer of the two (on a machine with a free core).

    .venv/bin/python benchmarks/libsumo_gil.py [MAP] [STEPS] [ROUNDS]
"""

from __future__ import annotations

import sys
import threading
import time

import libsumo._libsumo as raw

import maps
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.world import PursuitWorld


def _steps(k: int) -> None:
    for _ in range(k):
        raw.simulation_step(0.0)


def _python(k: int) -> None:
    x = 0
    for i in range(k):
        x += i * i


def main() -> None:
    map_name = sys.argv[1] if len(sys.argv) > 1 else "grid3x3"
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 300
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    path, n_bg, name = maps.resolve(map_name)
    world = PursuitWorld(RoadNetwork.from_file(path), Scenario.parse("P6-E3"), SimConfig(),
                         n_background=n_bg or 0)  # fmt: skip
    loop = 3_000_000
    try:
        for r in range(rounds):
            world.reset(seed=r)
            t0 = time.perf_counter()
            _steps(steps)
            a = time.perf_counter() - t0
            t0 = time.perf_counter()
            _python(loop)
            b = time.perf_counter() - t0
            th = threading.Thread(target=_steps, args=(steps,))
            t0 = time.perf_counter()
            th.start()
            _python(loop)
            th.join()
            c = time.perf_counter() - t0
            print(f"{name} round {r + 1}: {steps} steps {a:.3f} s, Python loop {b:.3f} s, "
                  f"together {c:.3f} s (sum {a + b:.3f}, max {max(a, b):.3f})")  # fmt: skip
    finally:
        world.close()


if __name__ == "__main__":
    main()
