"""Issue 11, must-show 1, greedy rows: swept and point SR (Wilson 95 %), mean steps, the
share of agent steps standing still, and teleports, over the 9 standard cells.

    .venv/bin/python benchmarks/greedy_table.py [--episodes 30] [--seed 0] [--workers 2]

``benchmarks/heuristics_table.sh`` runs the CLI bench with random as well.
"""

from __future__ import annotations

import argparse

from pepcrl_tools.bench.heuristics import run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    print("map scenario capture SR wilson95 mean_steps still(all) still(pursuers) teleports")
    for m in ("grid3x3", "grid4x5", "city"):
        for s in ("P6-E3", "P7-E4", "P8-E5"):
            for r in run(
                map_name=m, scenario=s, episodes=args.episodes, seed=args.seed,
                policies=("greedy",), captures=("swept", "point"), workers=args.workers,
            ):  # fmt: skip
                lo, hi = r.wilson()
                print(
                    m, s, r.capture, f"{r.sr:.2f}", f"{lo:.2f}-{hi:.2f}", f"{r.mean_steps:.1f}",
                    f"{r.still_share:.2f}", f"{r.pursuer_still_share:.2f}",
                    f"{r.teleports}/{r.agent_teleports}", flush=True,
                )  # fmt: skip


if __name__ == "__main__":
    main()
