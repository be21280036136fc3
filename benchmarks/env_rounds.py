"""``bench env`` ratios over rounds: median and spread of world / bare per map and detail.

Each round times every (map, detail) once (``bench_map`` with one reset of ``--steps``
steps), so a round holds one figure of each, and the machine's load drifts across all
of them alike; the load average is printed beside each round.

    .venv/bin/python benchmarks/env_rounds.py [--rounds 3] [--steps 300] [MAP ...]

``benchmarks/env_ab.sh OLD NEW`` runs it on two checkouts in alternating rounds.
"""

from __future__ import annotations

import argparse
import os
import statistics

from pepcrl_tools.bench.env import bench_map


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("maps", nargs="*", default=["grid3x3", "grid4x5", "city"])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--label", default="")
    args = ap.parse_args()
    ratios: dict[tuple[str, str], list[float]] = {}
    for r in range(args.rounds):
        load = os.getloadavg()[0]
        line = []
        for name in args.maps:
            for detail in ("agents", "full"):
                b = bench_map(name, steps=args.steps, rounds=1, detail=detail)
                ratios.setdefault((name, detail), []).append(b.ratio)
                line.append(f"{name}/{detail} {b.ratio:.3f} ({b.world_sps:.0f} steps/s)")
        print(f"{args.label} round {r + 1} (load {load:.2f}): " + ", ".join(line), flush=True)
    for (name, detail), v in ratios.items():
        print(f"{args.label} {name:8s} {detail:6s} median {statistics.median(v):.3f} "
              f"min {min(v):.3f} max {max(v):.3f} over {len(v)} rounds")  # fmt: skip


if __name__ == "__main__":
    main()
