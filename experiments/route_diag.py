"""Does the DQN learn what the route features say? An offline diagnostic (issue 12).

Loads cached random episodes of grid3x3 P6-E3 (``benchmarks/offline_dqn_check.py
--cache``), and over every stored junction transition prints:

* the mean scaled reward when the turn taken is the route-shortest one, and when not
  (is eq. 14's reward aligned with the road distance?);
* during offline training (uniform, each agent on its own entries), the share of
  transitions where argmax_a Q(s, a) is the route-shortest turn.

    .venv/bin/python experiments/route_diag.py --cache /work/exp/g40.pkl --steps 2000
"""

from __future__ import annotations

import argparse
import pickle

import numpy as np
import torch

import maps
from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner
from pepcrl_tools.sim.network import RoadNetwork


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", required=True)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--tau", type=float, default=0.01)
    ap.add_argument("--gamma", type=float, default=0.9)
    ap.add_argument("--algo", default="b-mvp")
    ap.add_argument("--set-hidden", default="64,64")
    ap.add_argument("--sampling", default="own", choices=("own", "all"))
    ap.add_argument("--route-gain", type=float, default=1.0, help="multiply the route table")
    args = ap.parse_args()
    torch.set_num_threads(1)
    net = RoadNetwork.from_file(maps.resolve("grid3x3")[0])
    with open(args.cache, "rb") as fh:
        episodes = pickle.load(fh)
    spec = LearnerSpec(
        n_pursuers=6,
        n_evaders=3,
        dqn=DQNConfig(
            lr=args.lr,
            tau=args.tau,
            gamma=args.gamma,
            hidden=tuple(int(x) for x in args.set_hidden.split(",")),
        ),
        cognition=CognitionConfig(lr=args.lr),
        pn=PNConfig(),
        train=TrainConfig(algo=args.algo, max_cap=6 * len(episodes), seed=0),
    )
    enc = MapEncoding.from_network(net)
    assert enc.route is not None
    object.__setattr__(enc, "route", enc.route * np.float32(args.route_gain))
    learner = PEPCRLLearner(spec, enc)
    for ep in episodes:
        learner.buffer.add_episode(ep)
    lengths, agents = learner.buffer.entry_lengths(), learner.buffer.entry_agents()
    pick = np.concatenate([np.full(int(k), i) for i, k in enumerate(lengths)])
    t = np.concatenate([np.arange(int(k)) for k in lengths])
    whole = learner.buffer.gather(pick, t)
    s = learner._batch_states(whole, next_state=False, grad=False)
    route = s[:, -3:].numpy()
    has_target = whole.targets[np.arange(len(pick)), whole.agent] >= 0
    best = route.argmin(axis=1)
    spread = route.max(axis=1) - route.min(axis=1)
    informative = has_target & (spread > 1e-6)
    took_best = whole.action == best
    r = whole.reward * spec.dqn.reward_scale
    print(f"{len(pick)} junction transitions, {int(informative.sum())} where the turns differ")
    for name, mask in (("shortest turn", took_best), ("other turn", ~took_best)):
        m = informative & mask
        mean, sd = r[m].mean(), r[m].std()
        print(f"  reward (scaled) after the {name}: {mean:.3f} ± {sd:.3f} (n={m.sum()})")
    rng = np.random.default_rng(0)
    every = np.flatnonzero(lengths > 0)
    own = [
        np.flatnonzero((agents == n) & (lengths > 0)) if args.sampling == "own" else every
        for n in range(6)
    ]

    def agreement() -> float:
        with torch.no_grad():
            q = learner.q_net(s.view(1, -1, s.shape[1]).expand(6, -1, -1))
        q_own = q[torch.from_numpy(whole.agent), torch.arange(len(pick))].numpy()
        return float((q_own.argmax(axis=1) == best)[informative].mean())

    print(f"step 0: argmax Q = shortest turn on {agreement():.3f} of informative rows")
    for it in range(args.steps):
        rows = np.stack([rng.choice(own[n], size=64) for n in range(6)])
        tt = np.floor(rng.random(rows.shape) * lengths[rows]).astype(np.int64)
        batch = learner.buffer.gather(rows.reshape(-1), tt.reshape(-1))
        loss, _, _ = learner.gradient_step(batch, torch.ones(6, 64))
        if (it + 1) % max(1, args.steps // 5) == 0:
            print(f"step {it + 1}: TD loss {float(loss.mean()):.2f}, agreement {agreement():.3f}")


if __name__ == "__main__":
    main()
