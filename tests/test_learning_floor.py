"""A tested floor for learning: on the tiny map a short training run must beat its own
untrained checkpoint over fixed evaluation seeds (issue 12). It trains with the
defaults of ``record --epochs`` except for the run's size, so a change that stops the
DQNs learning fails here, in the default suite."""

from __future__ import annotations

import numpy as np
import torch

import maps
from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner
from pepcrl_tools.agents.train import run_episode, train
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

    train_cfg = TrainConfig(
        algo="b-mvp", epochs=24, episodes_per_epoch=2, max_cap=30, updates_per_epoch=60, seed=2
    )
    dqn = DQNConfig(eps_decay_epochs=12)
    cfgs = dict(train_cfg=train_cfg, dqn_cfg=dqn, pn_cfg=PNConfig(), cognition_cfg=CognitionConfig())
    spec = LearnerSpec(
        n_pursuers=3, n_evaders=1, cognition=cfgs["cognition_cfg"], dqn=dqn, pn=cfgs["pn_cfg"],
        train=train_cfg,
    )  # fmt: skip
    untrained = PEPCRLLearner(spec, MapEncoding.from_network(net)).policy
    result = train(world, **cfgs)
    assert len(result.updates) == train_cfg.epochs - 5  # G (30 entries) is full after epoch 4
    w = world()
    try:
        before, after = _mean_reward(w, untrained), _mean_reward(w, result.learner.policy)
    finally:
        w.close()
    assert after > before + 1.0, (before, after)
