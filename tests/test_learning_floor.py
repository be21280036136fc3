"""A tested floor for learning: on the tiny map a short training run with the defaults
of ``record --epochs`` must beat its own untrained checkpoint over fixed evaluation
seeds (issue 12), so a change that stops the DQNs learning fails in the default suite."""

from __future__ import annotations

import numpy as np
import torch

import maps
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner
from pepcrl_tools.agents.train import run_episode, train
from pepcrl_tools.recording.configs import training_configs
from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.world import PursuitWorld

EVAL_SEEDS = list(range(500, 524))


def _mean_reward(world: PursuitWorld, policy) -> float:
    rewards = []
    for s in EVAL_SEEDS:
        r = run_episode(world, policy, seed=s)
        rewards.append(r.reward_sum.mean() / max(1, r.steps))
    return float(np.mean(rewards))


def test_training_on_tiny_beats_the_untrained_checkpoint():
    torch.set_num_threads(1)
    path, n_bg, _ = maps.resolve("tiny")
    net = RoadNetwork.from_file(path)
    sc = Scenario(n_pursuers=3, n_evaders=1)
    sim = SimConfig(max_steps=80, detail="agents")

    def world() -> PursuitWorld:
        return PursuitWorld(net, sc, sim, n_background=n_bg)

    cfgs = training_configs(
        algo="b-mvp", epochs=24, seed=2, scenario=sc, episodes_per_epoch=2, max_cap=30,
        updates_per_epoch=60, test_episodes=0,
    )  # fmt: skip
    spec = LearnerSpec(
        n_pursuers=3, n_evaders=1, cognition=cfgs["cognition"], dqn=cfgs["dqn"], pn=cfgs["pn"],
        train=cfgs["train"],
    )  # fmt: skip
    untrained = PEPCRLLearner(spec, MapEncoding.from_network(net)).policy
    result = train(
        world, train_cfg=cfgs["train"], dqn_cfg=cfgs["dqn"], pn_cfg=cfgs["pn"],
        cognition_cfg=cfgs["cognition"],
    )  # fmt: skip
    assert len(result.updates) == 24 - 5  # G (30 entries) is full after epoch 4
    w = world()
    try:
        before, after = _mean_reward(w, untrained), _mean_reward(w, result.learner.policy)
    finally:
        w.close()
    print(f"tiny floor: untrained {before:.2f}, trained {after:.2f}")
    # measured: 19.38 -> 25.43 with the route features (13.17 -> 22.76 before them); at
    # Table II's α 1e-4 and τ 0.001 (or a DQN step cut to lr 1e-9), 13.17 -> 14.36
    assert after > before + 5.0, (before, after)
