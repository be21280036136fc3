"""Score candidate city seeds by how greedy plays on them (issue 11).

For each netgenerate seed that ``maps.city_search`` accepts, build the city cut into a
scratch folder and play greedy (swept capture, the recipe's background) on P6-E3 and
P8-E5; prints SR, mean steps and the share of steps pursuers stood still.

    python experiments/city_candidates.py 1 18 25 27 --episodes 6
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np

import maps
from maps import city_search
from pepcrl_tools.agents.heuristics import make_heuristic
from pepcrl_tools.runner import episode_seed, run_episode
from pepcrl_tools.sim import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.world import PursuitWorld


def build_candidate(seed: int, out: Path) -> Path | None:
    c = city_search.cut(seed)
    if c is None:
        return None
    patch = out / f"patch{seed}.edg.xml"
    city_search.write_patch(c, patch)
    spec = maps.get_spec("city")
    ng = tuple((k, str(seed) if k == "seed" else v) for k, v in spec.netgenerate)
    nc = tuple(
        (k, str(patch) if k == "edge-files" else (",".join(c.tls) if k == "tls.set" else v))
        for k, v in spec.netconvert
    )
    spec = dataclasses.replace(spec, name=f"city{seed}", netgenerate=ng, netconvert=nc)
    return maps.build_one(spec, out)


def play(path: Path, scenario: str, episodes: int, n_bg: int) -> tuple[float, float, float, int]:
    net = RoadNetwork.from_file(path)
    sc = Scenario.parse(scenario)
    world = PursuitWorld(net, sc, SimConfig(detail="agents"), n_background=n_bg)
    policy = make_heuristic("greedy", net, sc)
    wins, steps, still, agent_tp = [], [], [0, 0], 0

    def on_step(frame, decision) -> None:
        still[0] += int((frame.pursuer_speed < 0.1).sum())
        still[1] += len(frame.pursuer_speed)

    try:
        for k in range(episodes):
            s = run_episode(world, policy, episode_seed(0, k), on_step=on_step)
            wins.append(s.success)
            steps.append(s.steps)
            agent_tp += s.agent_teleports
    finally:
        world.close()
    return float(np.mean(wins)), float(np.mean(steps)), still[0] / still[1], agent_tp


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("seeds", type=int, nargs="+")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--scenarios", default="P6-E3,P8-E5")
    args = ap.parse_args()
    n_bg = maps.get_spec("city").n_background
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            path = build_candidate(seed, Path(tmp))
            if path is None:
                print(f"seed {seed}: no fitting cut")
                continue
            net = RoadNetwork.from_file(path)
            km = sum(ln.length for ln in net.lanes) / 1000
            for scenario in args.scenarios.split(","):
                sr, steps, still, tp = play(path, scenario, args.episodes, n_bg)
                print(
                    f"seed {seed} ({net.n_edges} edges, {km:.1f} lane-km) {scenario}: "
                    f"SR {sr:.2f}, mean steps {steps:.0f}, pursuers still {still:.2f}, "
                    f"agent teleports {tp}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
