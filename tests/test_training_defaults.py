"""`record --epochs`' defaults give every learner with replay the same G: a Table III that
compares the algorithms, not their buffers (README, "Training defaults")."""

from __future__ import annotations

import pytest

from pepcrl_tools.agents import registry
from pepcrl_tools.agents.train import first_update_epoch
from pepcrl_tools.recording.configs import FAMILY_DQN, training_configs
from pepcrl_tools.sim.config import Scenario

ALGOS = [*registry.PEPCRL_FAMILY, *registry.BASELINES]


def _cfgs(algo: str, scenario: str = "P6-E3", max_cap: int | None = None) -> dict:
    return training_configs(algo=algo, epochs=80, seed=1, scenario=Scenario.parse(scenario),
                            episodes_per_epoch=2, max_cap=max_cap, updates_per_epoch=100,
                            test_episodes=1)  # fmt: skip


@pytest.mark.parametrize("algo", ALGOS)
def test_every_learner_with_replay_keeps_40_episodes_and_starts_at_epoch_5(algo):
    cfgs = _cfgs(algo)
    train = cfgs["train"]
    if algo == "ppo":  # on-policy: one epoch's episodes, an update every epoch
        assert (train.max_cap, train.learn_start) == (12, 0)
        assert first_update_epoch(train, 6) == 1
    else:
        assert (train.max_cap, train.learn_start) == (240, 60)
        assert first_update_epoch(train, 6) == 5
    # F learns alike for all but PPO, whose F trains at 1e-4 (COGNITION_BY_ALGO)
    assert cfgs["cognition"].lr == pytest.approx(1e-4 if algo == "ppo" else 1e-3)


@pytest.mark.parametrize("algo", ALGOS)
def test_an_explicit_max_cap_is_kept_and_bounds_the_warm_up(algo):
    train = _cfgs(algo, max_cap=6)["train"]
    if algo == "ppo":
        assert (train.max_cap, train.learn_start) == (12, 0)
    else:
        assert (train.max_cap, train.learn_start) == (6, 6)  # G full after epoch 0
        assert first_update_epoch(train, 6) == 1


def test_ppo_updates_every_epoch_whatever_max_cap_says():
    # a --max-cap above PPO's one-epoch G once left it waiting for entries it never holds
    train = _cfgs("ppo", "P8-E5", max_cap=240)["train"]
    assert train.max_cap == 16 and first_update_epoch(train, 8) == 1


def test_the_dqn_baseline_learns_at_the_familys_rate():
    dqn, family = _cfgs("dqn")["dqn"], _cfgs("b-mvp")["dqn"]
    assert (dqn.lr, dqn.tau) == (family.lr, family.tau) == (FAMILY_DQN["lr"], FAMILY_DQN["tau"])
    assert dqn.batch_size == family.batch_size and dqn.gamma == family.gamma
