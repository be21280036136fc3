"""Which road distance should the route features measure? (issue 12)

Plays grid3x3 P6-E3 with each pursuer chasing its nearest evader (b-mvp's targets) and
taking the turn that the route table says is shortest, on ``N`` episode seeds drawn
from ``--eval-seed`` as ``experiments/probe_learning.py`` draws them, and prints AR
and SR for three policies:

* ``meet``: toward the start of the target's meeting edge (head-on; the route table);
* ``tail``: toward the start of the target's own edge (behind it);
* ``random``.

    .venv/bin/python experiments/route_greedy.py --episodes 10
"""

from __future__ import annotations

import argparse

import numpy as np

import maps
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.heuristics import RandomPolicy
from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.targets import cover_targets, nearest_targets
from pepcrl_tools.sim.world import PursuitWorld


def _targets(rule: str, frame: object, enc: MapEncoding) -> np.ndarray:
    if rule == "nearest":
        return nearest_targets(frame)  # type: ignore[arg-type]
    dist = enc.route_distances(frame.pursuer_lane, frame.evader_lane).astype(np.float64)  # type: ignore[attr-defined]
    dist[:, np.asarray(frame.evader_captured, bool)] = np.inf  # type: ignore[attr-defined]
    if not np.isfinite(dist).any():
        return np.full(dist.shape[0], -1, np.int64)
    if rule == "road":
        return dist.argmin(axis=1).astype(np.int64)
    if rule == "cover":
        return cover_targets(dist)
    raise SystemExit(f"unknown target rule {rule!r}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--eval-seed", type=int, default=7)
    ap.add_argument("--policies", default="meet,tail,random")
    ap.add_argument(
        "--targets",
        default="nearest",
        help="comma list: nearest (straight line, b-mvp's), road (nearest by the route "
        "table), cover (greedy's assignment over route-table costs: every evader first)",
    )
    args = ap.parse_args()
    path, n_bg, _ = maps.resolve("grid3x3")
    net = RoadNetwork.from_file(path)
    enc = MapEncoding.from_network(net)
    assert enc.route is not None
    sc = Scenario.parse("P6-E3")
    world = PursuitWorld(net, sc, SimConfig(), n_background=n_bg)
    lane_edge = np.array([ln.edge for ln in net.lanes])
    # the route table measures to the meeting edge; a lane whose meeting edge is its own
    # edge's reverse: map lane j to a lane of its meeting edge to undo that for 'tail'
    meet = net.meeting_edges()
    undo = np.array([net.edges[int(meet[e])].lanes[0] for e in lane_edge])
    seeds = np.random.default_rng(args.eval_seed).integers(0, 2**31 - 1, size=args.episodes)
    runs = [(p, t) for p in args.policies.split(",") for t in args.targets.split(",")]
    for name, rule in runs:
        if name == "random" and rule != runs[0][1]:
            continue
        rnd = RandomPolicy(net, sc, seed=0)
        ar, sr = [], []
        for s in seeds.tolist():
            frame = world.reset(int(s))
            rnd.reset(int(s))
            total, steps = 0.0, 0
            while not (frame.terminated or frame.truncated):
                if name == "random":
                    d = rnd.act(frame)
                    actions, targets = d.actions, d.targets
                else:
                    targets = _targets(rule, frame, enc)
                    lane_e = np.asarray(frame.evader_lane)
                    lane_t = np.where(targets >= 0, lane_e[np.maximum(targets, 0)], -1)
                    if name == "tail":
                        lane_t = np.where(lane_t >= 0, undo[np.maximum(lane_t, 0)], -1)
                    feats = enc.route_features(np.asarray(frame.pursuer_lane), lane_t)
                    actions = feats.argmin(axis=1)
                frame = world.step(actions, targets)
                total += float(np.mean(frame.pursuer_reward))
                steps += 1
            ar.append(total / max(1, steps))
            sr.append(bool(world.summary().success))
        print(
            f"{name:6s} {rule:8s} AR {np.mean(ar):6.2f}  SR {np.mean(sr):.2f}"
            f"  ({len(seeds)} episodes)"
        )
    world.close()


if __name__ == "__main__":
    main()
