"""Is it the targets or the turns? (issue 12)

Plays a trained pepcrl checkpoint on grid3x3 P6-E3 over ``--episodes`` seeds drawn from
``--eval-seed`` (as ``experiments/route_greedy.py`` draws them) in four forms:

* ``policy``: the checkpoint as it is (its W_g targets, its Q turns);
* ``route-turns``: its targets, but each turn the route table's shortest toward them;
* ``road-targets``: targets covering the evaders by road distance (``cover`` on the
  route table's distances), its own Q turns toward them;
* ``agree``: (printed for ``policy``) the share of decisions on a lane's last frame
  (the turn SUMO takes) where the Q turn is as short as the table's shortest.

    .venv/bin/python experiments/hybrid_eval.py runs/learn-ls/pepcrl-s1 --episodes 30
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

import maps
from pepcrl_tools.agents import pepcrl_policy
from pepcrl_tools.agents.pepcrl_build import load_policy
from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.targets import cover_targets
from pepcrl_tools.sim.world import PursuitWorld


def _last_checkpoint(run: Path) -> Path:
    if (run / "cognition.ckpt").is_file():
        return run
    return sorted((run / "checkpoints").glob("epoch_*"))[-1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--eval-seed", type=int, default=7)
    ap.add_argument("--forms", default="policy,route-turns,road-targets")
    args = ap.parse_args()
    torch.set_num_threads(1)  # as record runs it; more threads only fight on a busy CPU
    path, n_bg, _ = maps.resolve("grid3x3")
    net = RoadNetwork.from_file(path)
    sc = Scenario.parse("P6-E3")
    world = PursuitWorld(net, sc, SimConfig(), n_background=n_bg)
    policy = load_policy(_last_checkpoint(args.run))
    enc = policy.map
    seeds = np.random.default_rng(args.eval_seed).integers(0, 2**31 - 1, size=args.episodes)
    original = pepcrl_policy.select_targets
    lane_edge = np.array([ln.edge for ln in net.lanes])
    for form in args.forms.split(","):
        current: dict[str, object] = {}

        def road_cover(w, cap, rule="argmax", current=current):  # noqa: ANN001, ANN202
            f = current["frame"]
            d = enc.route_distances(f.pursuer_lane, f.evader_lane).astype(np.float64)
            d[:, np.asarray(cap, bool)] = np.inf
            return cover_targets(d)

        pepcrl_policy.select_targets = road_cover if form == "road-targets" else original
        ar, sr, agree = [], [], []
        for s in seeds.tolist():
            frame = world.reset(int(s))
            policy.reset(int(s))
            total, steps = 0.0, 0
            while not (frame.terminated or frame.truncated):
                current["frame"] = frame
                d = policy.act(frame)
                actions = d.actions
                lane_p = np.asarray(frame.pursuer_lane)
                lane_t = np.where(
                    d.targets >= 0, np.asarray(frame.evader_lane)[np.maximum(d.targets, 0)], -1
                )
                feats = enc.route_features(lane_p, lane_t)
                best = feats.argmin(axis=1)
                # a turn as short as the shortest (a grid has many ties) counts as agreeing
                short = feats[np.arange(len(best)), d.actions] <= feats.min(axis=1) + 1e-6
                if form == "route-turns":
                    actions = best
                nxt = world.step(actions, d.targets)
                # a lane's last frame: the pursuer is on another edge on the next frame
                turned = lane_edge[np.asarray(nxt.pursuer_lane)] != lane_edge[lane_p]
                live = turned & (d.targets >= 0)
                agree.extend(short[live].tolist())
                frame = nxt
                total += float(np.mean(frame.pursuer_reward))
                steps += 1
            ar.append(total / max(1, steps))
            sr.append(bool(world.summary().success))
        line = f"{form:13s} AR {np.mean(ar):6.2f}  SR {np.mean(sr):.2f}"
        if form == "policy":
            line += f"  Q turn as short as the table's on {np.mean(agree):.2f}"
            line += f" of {len(agree)} crossings"
        print(line + f"  ({len(seeds)} episodes)", flush=True)
    pepcrl_policy.select_targets = original
    world.close()


if __name__ == "__main__":
    main()
