"""Can PEPCRL-MVP's DQNs learn their decisions at all? An offline check, no PN, no schedule.

Collects ``--episodes`` ε = 1 (random) episodes on grid3x3 P6-E3 into G, then trains
every agent on its own entries, uniformly, for ``--steps`` gradient steps, and prints
the TD loss and the greedy policy's mean reward per step and success rate over
``--eval`` episodes every fifth of the way. It isolates the DQN path planner (state
encoding, decision mode, α, τ) from the online loop (Algorithm 2, the PN, ε).

    .venv/bin/python benchmarks/offline_dqn_check.py --decision junction --lr 1e-3 --tau 0.01
    .venv/bin/python benchmarks/offline_dqn_check.py --decision junction --lr 1e-4 --tau 0.001
"""

from __future__ import annotations

import argparse
import os
import pickle
import time

import numpy as np
import torch

import maps
from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner
from pepcrl_tools.agents.train import run_episode
from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.world import PursuitWorld


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--decision", default="junction", choices=("junction", "lane", "step"))
    ap.add_argument("--algo", default="b-mvp", choices=("pepcrl", "a-mvp", "b-mvp"))
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--eval", type=int, default=6)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--tau", type=float, default=0.01)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument(
        "--sampling", default="own", choices=("own", "all"),
        help="own: agent n trains on its own entries; all: on every agent's (as G is shared)",
    )  # fmt: skip
    ap.add_argument("--cache", default=None, help="pickle of the collected episodes (reused)")
    ap.add_argument("--seed", type=int, default=0, help="network and sampling seed")
    ap.add_argument(
        "--paired", type=int, default=0,
        help="after training, evaluate the final, the untrained and the random policy on "
        "this many episode seeds drawn as experiments/probe_learning.py draws them (--eval-seed)",
    )  # fmt: skip
    ap.add_argument("--eval-seed", type=int, default=7)
    args = ap.parse_args()
    torch.set_num_threads(1)
    path, n_bg, _ = maps.resolve("grid3x3")
    net = RoadNetwork.from_file(path)
    sc = Scenario(n_pursuers=6, n_evaders=3)
    world = PursuitWorld(net, sc, SimConfig(), n_background=n_bg)
    spec = LearnerSpec(
        n_pursuers=sc.n_pursuers,
        n_evaders=sc.n_evaders,
        dqn=DQNConfig(decision=args.decision, lr=args.lr, tau=args.tau),
        cognition=CognitionConfig(lr=args.lr),
        pn=PNConfig(),
        train=TrainConfig(algo=args.algo, max_cap=sc.n_pursuers * args.episodes, seed=args.seed),
    )
    learner = PEPCRLLearner(spec, MapEncoding.from_network(net))
    untrained = PEPCRLLearner(spec, MapEncoding.from_network(net)).policy
    t0 = time.perf_counter()
    if args.cache and os.path.exists(args.cache):
        with open(args.cache, "rb") as fh:
            episodes = pickle.load(fh)
    else:
        episodes = []
        for i in range(args.episodes):
            res = run_episode(
                world, learner.policy, seed=1000 + i, epsilon=1.0, rngs=learner.explore_rngs(0, i)
            )
            episodes.append(res.arrays)
        if args.cache:
            with open(args.cache, "wb") as fh:
                pickle.dump(episodes, fh)
    for ep in episodes:
        learner.buffer.add_episode(ep)
    lengths, agents = learner.buffer.entry_lengths(), learner.buffer.entry_agents()
    print(
        f"G: {len(learner.buffer)} experiences, {int(lengths.sum())} {args.decision} "
        f"transitions ({time.perf_counter() - t0:.0f} s)"
    )

    def evaluate() -> str:
        out = [run_episode(world, learner.policy, seed=5000 + j) for j in range(args.eval)]
        reward = np.mean([r.reward_sum.mean() / r.steps for r in out])
        success = np.mean([r.summary.success for r in out])
        return f"greedy reward/step {reward:.2f}, SR {success:.2f}"

    print(f"untrained: {evaluate()}")
    rng = np.random.default_rng(args.seed)
    every = np.flatnonzero(lengths > 0)
    own = [
        np.flatnonzero((agents == n) & (lengths > 0)) if args.sampling == "own" else every
        for n in range(sc.n_pursuers)
    ]
    for it in range(args.steps):
        pick = np.stack([rng.choice(own[n], size=args.batch) for n in range(sc.n_pursuers)])
        t = np.floor(rng.random(pick.shape) * lengths[pick]).astype(np.int64)
        batch = learner.buffer.gather(pick.reshape(-1), t.reshape(-1))
        loss, _, _ = learner.gradient_step(batch, torch.ones(sc.n_pursuers, args.batch))
        if (it + 1) % max(1, args.steps // 5) == 0:
            print(f"step {it + 1}: TD loss {loss.mean():.2f}, {evaluate()}", flush=True)
    if args.paired:
        _paired(world, net, sc, learner.policy, untrained, args)


def _paired(world, net, sc, final, untrained, args) -> None:  # type: ignore[no-untyped-def]
    """AR of final, untrained and random on the probes' evaluation seeds, paired."""
    from pepcrl_tools.agents.heuristics import RandomPolicy

    seeds = np.random.default_rng(args.eval_seed).integers(0, 2**31 - 1, size=args.paired)
    rnd = RandomPolicy(net, sc, seed=0)
    ar: dict[str, list[float]] = {"final": [], "untrained": [], "random": []}
    for s in seeds.tolist():
        for name, pol in (("final", final), ("untrained", untrained), ("random", rnd)):
            frame = world.reset(int(s))
            pol.reset(int(s))
            total, steps = 0.0, 0
            while not (frame.terminated or frame.truncated):
                d = pol.act(frame)
                frame = world.step(d.actions, d.targets)
                total += float(np.mean(frame.pursuer_reward))
                steps += 1
            ar[name].append(total / max(1, steps))
    a = {k: np.array(v) for k, v in ar.items()}
    for k, v in a.items():
        print(f"paired {k:9s} AR {v.mean():7.2f}")
    for other in ("untrained", "random"):
        d = a["final"] - a[other]
        half = 1.96 * d.std(ddof=1) / np.sqrt(len(d))
        print(f"paired final-{other:9s} {d.mean():+7.2f} ± {half:5.2f} ({len(d)} episodes)")


if __name__ == "__main__":
    main()
