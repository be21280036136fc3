"""The ceiling of ``bench env``'s ratio, call by call (issue 17, line 1): every libsumo
call a world step makes besides ``simulationStep()``, and the ratio the world would
reach if its own Python cost nothing (:mod:`pepcrl_tools.bench.ceiling`;
``pepcrl-tools bench env --ceiling`` prints the last two figures per map).

300 steps of P6-E3, every pursuer straight with its nearest evader as target (chosen
outside the timed call), 3 rounds (episodes from seeds 0 to 2); medians per step.

    .venv/bin/python benchmarks/step_floor.py [MAP] [DETAIL]
"""

from __future__ import annotations

import sys

from pepcrl_tools.bench.ceiling import libsumo_calls


def main() -> None:
    map_name = sys.argv[1] if len(sys.argv) > 1 else "grid3x3"
    detail = sys.argv[2] if len(sys.argv) > 2 else "agents"
    c = libsumo_calls(map_name, detail=detail)
    own = "the world's own Python"
    print(f"{c.map_name}, detail {detail}: us per world step, median of 3 rounds")
    print(f"  (timing wrapper: {c.wrapper_ns:.0f} ns a call; taken off)")
    print(f"  {'simulationStep':34s} {c.sumo_us:7.1f}")
    for k, v in c.calls_us.items():
        if v >= 0.1:
            print(f"  {k:34s} {v:7.1f}")
    print(f"  {'libsumo outside simulationStep':34s} {c.outside_us:7.1f}")
    print(f"  {own:34s} {c.python_us:7.1f}")
    print(f"  {'TOTAL':34s} {c.total_us:7.1f}  ({c.calls_per_step:.0f} libsumo calls a step)")
    print(f"  world / bare = {c.ratio:.3f}; ceiling with no Python = {c.ceiling:.3f}")


if __name__ == "__main__":
    main()
