"""What blocks online learning? A quick in-process probe of Algorithm 2 (no recording).

Trains pepcrl (or a-mvp / b-mvp) on one map and scenario with any ``--set`` overrides
(the same syntax and fields as ``pepcrl-tools record --set``), then evaluates the
untrained policy (the same seeded networks before any update), the final policy and
``random`` on the same ``--eval`` episode seeds, and prints AR (mean per-step reward
per pursuer), SR and the paired AR differences with 95 % t intervals. It is for
finding settings fast; claims are made with the recorded runs of
``experiments/learning.sh`` (100 evaluation episodes, the CLI and its logs).

    .venv/bin/python experiments/probe_learning.py --epochs 60 --set dqn.lr=1e-3
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
import torch

import maps
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.heuristics import RandomPolicy
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner
from pepcrl_tools.agents.train import train
from pepcrl_tools.recording.configs import apply_overrides, training_configs
from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.world import PursuitWorld

T95 = 1.96


def _episode(world: PursuitWorld, policy: object, seed: int) -> tuple[float, bool, int]:
    frame = world.reset(seed)
    policy.reset(seed)  # type: ignore[attr-defined]
    total = np.zeros(world.scenario.n_pursuers)
    steps = 0
    while not (frame.terminated or frame.truncated):
        d = policy.act(frame)  # type: ignore[attr-defined]
        frame = world.step(d.actions, d.targets)
        total += np.asarray(frame.pursuer_reward, dtype=np.float64)
        steps += 1
    s = world.summary()
    return float(total.mean() / max(1, steps)), bool(s.success), steps


def _mean_ci(x: np.ndarray) -> str:
    m = float(np.mean(x))
    h = T95 * float(np.std(x, ddof=1)) / math.sqrt(len(x)) if len(x) > 1 else float("nan")
    return f"{m:7.2f} ± {h:5.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="grid3x3")
    ap.add_argument("--scenario", default="P6-E3")
    ap.add_argument("--algo", default="pepcrl")
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--episodes-per-epoch", type=int, default=2)
    ap.add_argument("--max-cap", type=int, default=None)
    ap.add_argument("--updates-per-epoch", type=int, default=50)
    ap.add_argument("--eval", type=int, default=30)
    ap.add_argument("--eval-seed", type=int, default=7)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--json", default=None, help="write the figures to this file")
    args = ap.parse_args()
    torch.set_num_threads(1)
    sc = Scenario.parse(args.scenario)
    path, n_bg, _ = maps.resolve(args.map)
    net = RoadNetwork.from_file(path)
    world = PursuitWorld(net, sc, SimConfig(), n_background=n_bg)
    cfgs = training_configs(
        algo=args.algo, epochs=args.epochs, seed=args.seed, scenario=sc,
        episodes_per_epoch=args.episodes_per_epoch, max_cap=args.max_cap,
        updates_per_epoch=args.updates_per_epoch, test_episodes=0,
    )  # fmt: skip
    cfgs = apply_overrides(cfgs, args.set)
    spec = LearnerSpec(
        n_pursuers=sc.n_pursuers, n_evaders=sc.n_evaders, cognition=cfgs["cognition"],
        dqn=cfgs["dqn"], pn=cfgs["pn"], train=cfgs["train"],
    )  # fmt: skip
    untrained = PEPCRLLearner(spec, MapEncoding.from_network(net)).policy
    t0 = time.perf_counter()
    result = train(
        lambda: world, train_cfg=cfgs["train"], dqn_cfg=cfgs["dqn"], pn_cfg=cfgs["pn"],
        cognition_cfg=cfgs["cognition"],
    )  # fmt: skip
    train_s = time.perf_counter() - t0
    final = result.learner.policy
    world = PursuitWorld(net, sc, SimConfig(), n_background=n_bg)  # train() closed its world
    rnd = RandomPolicy(net, sc, seed=0)
    rng = np.random.default_rng(args.eval_seed)
    seeds = rng.integers(0, 2**31 - 1, size=args.eval).tolist()
    rows: dict[str, list[tuple[float, bool, int]]] = {"final": [], "untrained": [], "random": []}
    for s in seeds:
        for name, pol in (("final", final), ("untrained", untrained), ("random", rnd)):
            rows[name].append(_episode(world, pol, int(s)))
    world.close()
    ar = {k: np.array([r[0] for r in v]) for k, v in rows.items()}
    sr = {k: float(np.mean([r[1] for r in v])) for k, v in rows.items()}
    n_updates = len(result.updates)
    print(f"# {args.algo} {args.map} {args.scenario} epochs={args.epochs} sets={args.set}")
    print(f"train {train_s:.0f} s, {n_updates} learner updates; eval {args.eval} episodes")
    for k in ("final", "untrained", "random"):
        print(f"  {k:9s} AR {_mean_ci(ar[k])}  SR {sr[k]:.2f}")
    print(f"  final-untrained {_mean_ci(ar['final'] - ar['untrained'])}")
    print(f"  final-random    {_mean_ci(ar['final'] - ar['random'])}")
    curve = result.epoch_rewards.mean(axis=1)
    fifths = np.array_split(curve, 5)
    print("  train reward/step by fifth:", " ".join(f"{c.mean():.2f}" for c in fifths))
    losses = [float(np.mean(u.dqn_loss)) for u in result.updates]
    if losses:
        parts = np.array_split(losses, min(5, len(losses)))
        print("  dqn loss by fifth:", " ".join(f"{np.mean(c):.3f}" for c in parts))
    if args.json:
        out = {
            "args": vars(args), "train_s": train_s, "updates": n_updates,
            "ar": {k: v.tolist() for k, v in ar.items()}, "sr": sr, "curve": curve.tolist(),
        }  # fmt: skip
        with open(args.json, "w") as fh:
            json.dump(out, fh)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
