"""Greedy alone (swept capture), 30 episodes per city scenario: the quick check behind
issue 11's city cells, before the full `benchmarks/heuristics_table.sh` sweep.

    python experiments/greedy_city_check.py --map city --episodes 30
"""

from __future__ import annotations

import argparse

from pepcrl_tools.bench.heuristics import run


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--map", default="city")
    ap.add_argument("--scenarios", default="P6-E3,P7-E4,P8-E5")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    for sc in args.scenarios.split(","):
        (r,) = run(
            map_name=args.map,
            scenario=sc,
            episodes=args.episodes,
            policies=("greedy",),
            captures=("swept",),
            workers=args.workers,
        )
        print(
            f"{r.map_name} {r.scenario} greedy swept: SR {r.sr:.2f} ({r.successes}/{r.episodes}), "
            f"mean steps {r.mean_steps:.1f}, still {r.still_share:.2f}, "
            f"agent teleports {r.agent_teleports}",
            flush=True,
        )


if __name__ == "__main__":
    main()
