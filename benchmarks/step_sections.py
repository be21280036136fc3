"""Where one PursuitWorld.step goes, without a profiler's distortion (issue 17).

cProfile (``bench env --profile``) charges its own cost to every Python call, which
inflates the Python side of a step. Here each part of the step is wrapped in a
perf_counter pair instead (about 0.2 us per wrapped call): SUMO's simulationStep, the
lane counts, the background upkeep, reading the subscriptions, the observation, the
captures and rewards (observe.score, with its capture test, target distances and eq. 14
shown inside it) and the route changes; "rest of step" is what the step spends outside
them. 300 steps of P6-E3 with every pursuer driving straight and
its nearest evader as target (chosen outside the timed call), 3 rounds (episodes from
seeds 0, 1 and 2): the median per step and the range over the rounds.

    .venv/bin/python benchmarks/step_sections.py [MAP] [DETAIL]
"""

from __future__ import annotations

import statistics
import sys
from typing import Any

from pepcrl_tools.bench.ceiling import timed
from pepcrl_tools.bench.env import play_timed, timing_world
from pepcrl_tools.sim import observe
from pepcrl_tools.sim import world as W

STEPS, ROUNDS = 300, 3

SECTIONS: tuple[tuple[Any, str, str], ...] = (
    (W.PursuitWorld, "_sim_step", "sumo step"),
    (W.PursuitWorld, "_count_lanes", "lane counts"),
    (W.PursuitWorld, "_maintain_background", "background"),
    (observe, "read_agents", "agent reads"),
    (W.PursuitWorld, "_observe", "observe"),
    (observe, "score", "captures and rewards"),
    # inside "captures and rewards" (indented: not counted again in the rest)
    (observe, "capture_matrix", "  capture test"),
    (observe, "target_distances", "  target distances"),
    (observe.reward, "pursuit_rewards", "  eq. 14"),
    (W.PursuitWorld, "_set_route", "route changes"),
)
"""The parts of a step: (owner, attribute, label), SUMO's step first; an indented label
lies inside the unindented one above it and is not counted again in the rest."""


def main() -> None:
    map_name = sys.argv[1] if len(sys.argv) > 1 else "grid3x3"
    detail = sys.argv[2] if len(sys.argv) > 2 else "agents"
    acc: dict[str, list[float]] = {}  # label -> [seconds, calls]
    for owner, name, label in SECTIONS:
        setattr(owner, name, timed(getattr(owner, name), acc.setdefault(label, [0.0, 0.0])))
    world, _, _ = timing_world(map_name, "P6-E3", detail)
    rounds = []
    try:
        for r in range(ROUNDS):
            frame = world.reset(seed=r)
            for slot in acc.values():
                slot[0] = slot[1] = 0.0
            total, n = play_timed(world, frame, STEPS)
            row = {k: s / n * 1e6 for k, (s, c) in acc.items() if c}
            row["rest of step"] = total / n * 1e6 - sum(
                v for k, v in row.items() if not k.startswith(" ")
            )
            row["TOTAL"] = total / n * 1e6
            rounds.append(row)
    finally:
        world.close()
    print(f"{map_name}, detail {detail}: us per world step, median of {ROUNDS} rounds (range)")
    # every part any round saw, in SECTIONS order (a part a round never entered, such
    # as the capture test on a round without near misses, counts 0 there)
    seen = {k for r in rounds for k in r}
    keys = [label for _, _, label in SECTIONS if label in seen] + ["rest of step", "TOTAL"]
    for key in keys:
        vals = [r.get(key, 0.0) for r in rounds]
        print(f"  {key:22s} {statistics.median(vals):7.1f}  ({min(vals):.1f}-{max(vals):.1f})")
    sumo = statistics.median(r["sumo step"] for r in rounds)
    print(f"  world / bare = {sumo / statistics.median(r['TOTAL'] for r in rounds):.3f}")


if __name__ == "__main__":
    main()
