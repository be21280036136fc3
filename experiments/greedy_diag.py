"""Why does greedy fail on a map? Per episode: success, steps, captures, agent stand-still
share, agent teleports, and per pursuer where it stood still longest (edge id).

    python experiments/greedy_diag.py --map city --scenario P6-E3 --episodes 4
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

import maps
from pepcrl_tools.agents.heuristics import make_heuristic
from pepcrl_tools.runner import episode_seed, run_episode
from pepcrl_tools.sim import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.world import PursuitWorld


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--map", default="city")
    ap.add_argument("--scenario", default="P6-E3")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--background", type=int, default=None)
    ap.add_argument("--policy", default="greedy")
    args = ap.parse_args()
    path, n_bg, _ = maps.resolve(args.map)
    net = RoadNetwork.from_file(path)
    sc = Scenario.parse(args.scenario)
    bg = args.background if args.background is not None else (n_bg or 0)
    world = PursuitWorld(net, sc, SimConfig(detail="agents"), n_background=bg)
    policy = make_heuristic(args.policy, net, sc)
    lane_edge = np.array([ln.edge for ln in net.lanes])
    for k in range(args.episodes):
        s = episode_seed(args.seed, k)
        still = np.zeros(sc.n_pursuers + sc.n_evaders, int)
        where: list[Counter[str]] = [Counter() for _ in range(sc.n_pursuers + sc.n_evaders)]

        def on_step(frame, decision, still=still, where=where) -> None:
            sp = np.concatenate([frame.pursuer_speed, frame.evader_speed])
            ln = np.concatenate([frame.pursuer_lane, frame.evader_lane])
            live = np.concatenate([np.ones(sc.n_pursuers, bool), ~frame.evader_captured])
            for i in np.flatnonzero((sp < 0.1) & live):
                still[i] += 1
                where[i][net.edges[lane_edge[ln[i]]].id] += 1

        summ = run_episode(world, policy, s, on_step=on_step)
        caps = [(c.step, c.evader) for c in summ.captures]
        print(
            f"ep {k}: success={summ.success} steps={summ.steps} caps={caps} "
            f"tp={summ.teleports}/{summ.agent_teleports} "
            f"still_share={still.sum() / (summ.steps * len(still)):.2f}"
        )
        for i, c in enumerate(where):
            if c:
                print(f"   agent {i}: still {still[i]} steps, top {c.most_common(3)}")
    world.close()


if __name__ == "__main__":
    main()
