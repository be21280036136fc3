"""Which Q-head learns the route features from noisy junction rewards? (issue 12)

On cached random grid3x3 P6-E3 episodes (``benchmarks/offline_dqn_check.py --cache``),
with the states of an untrained b-mvp learner (route features on) held fixed, train one
Q-network shared by the pursuers by DQN (target network, soft updates) and report how
often argmax_a Q(s, a) is the route-shortest turn:

* ``plain``: the paper's head, an MLP from s to the three Q-values;
* ``factored``: one MLP scores each turn from [s without the route, route_a, one-hot a].

    .venv/bin/python experiments/route_heads.py --cache /work/exp/g40.pkl --head factored
"""

from __future__ import annotations

import argparse
import pickle

import numpy as np
import torch
from torch import nn

import maps
from pepcrl_tools.agents.config import DQNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner
from pepcrl_tools.sim.network import RoadNetwork


class Head(nn.Module):
    def __init__(self, s_dim: int, hidden: int, factored: bool) -> None:
        super().__init__()
        self.factored = factored
        in_dim = s_dim - 3 + 1 + 3 if factored else s_dim
        out = 1 if factored else 3
        self.net = nn.Sequential(
            nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, out),
        )  # fmt: skip

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        if not self.factored:
            return self.net(s)
        base, route = s[:, :-3], s[:, -3:]
        eye = torch.eye(3).expand(s.shape[0], 3, 3)
        x = torch.cat([base[:, None].expand(-1, 3, -1), route[..., None], eye], 2)
        return self.net(x).squeeze(2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cache", required=True)
    ap.add_argument("--head", default="plain", choices=("plain", "factored"))
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--gamma", type=float, default=0.9)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--wd", type=float, default=0.0, help="Adam weight decay")
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    net = RoadNetwork.from_file(maps.resolve("grid3x3")[0])
    with open(args.cache, "rb") as fh:
        episodes = pickle.load(fh)
    spec = LearnerSpec(
        n_pursuers=6, n_evaders=3, dqn=DQNConfig(),
        train=TrainConfig(algo="b-mvp", max_cap=6 * len(episodes), seed=0),
    )  # fmt: skip
    learner = PEPCRLLearner(spec, MapEncoding.from_network(net))
    for ep in episodes:
        learner.buffer.add_episode(ep)
    lengths = learner.buffer.entry_lengths()
    pick = np.concatenate([np.full(int(k), i) for i, k in enumerate(lengths)])
    t = np.concatenate([np.arange(int(k)) for k in lengths])
    b = learner.buffer.gather(pick, t)
    s = learner._batch_states(b, next_state=False, grad=False)
    s2 = learner._batch_states(b, next_state=True, grad=False)
    a = torch.from_numpy(b.action)
    r = torch.from_numpy(b.reward) * spec.dqn.reward_scale
    live = torch.from_numpy(~b.terminated).float()
    route = s[:, -3:].numpy()
    best = route.argmin(1)
    own_target = b.targets[np.arange(len(b.agent)), b.agent]
    informative = (route.max(1) - route.min(1) > 1e-6) & (own_target >= 0)
    # held out: the rows of the last quarter of the episodes (entries are in episode order)
    held = pick >= int(0.75 * len(lengths))
    train_rows = np.flatnonzero(~held)
    q = Head(s.shape[1], args.hidden, args.head == "factored")
    q_t = Head(s.shape[1], args.hidden, args.head == "factored")
    q_t.load_state_dict(q.state_dict())
    opt = torch.optim.AdamW(q.parameters(), lr=args.lr, weight_decay=args.wd)
    rng = np.random.default_rng(args.seed)
    for it in range(args.steps + 1):
        if it % max(1, args.steps // 5) == 0:
            with torch.no_grad():
                hit = q(s).argmax(1).numpy() == best
            print(
                f"{args.head} step {it}: agreement train {hit[informative & ~held].mean():.3f}"
                f" held-out {hit[informative & held].mean():.3f}",
                flush=True,
            )
        idx = torch.from_numpy(rng.choice(train_rows, 384))
        with torch.no_grad():
            y = r[idx] + args.gamma * live[idx] * q_t(s2[idx]).max(1).values
        qa = q(s[idx]).gather(1, a[idx, None]).squeeze(1)
        loss = 0.5 * (y - qa).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(q.parameters(), 10.0)
        opt.step()
        with torch.no_grad():
            for p, pt in zip(q.parameters(), q_t.parameters(), strict=True):
                pt.mul_(0.99).add_(0.01 * p)


if __name__ == "__main__":
    main()
