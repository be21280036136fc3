"""PEPCRL-MVP's training loop on the real SUMO world (slow: run with -m slow)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libsumo")

from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig  # noqa: E402
from pepcrl_tools.agents.pepcrl import load_policy  # noqa: E402
from pepcrl_tools.agents.train import evaluate, train  # noqa: E402
from pepcrl_tools.sim.config import Scenario, SimConfig  # noqa: E402
from pepcrl_tools.sim.network import RoadNetwork  # noqa: E402
from pepcrl_tools.sim.world import PursuitWorld  # noqa: E402

MAPS = Path(__file__).resolve().parents[1] / "maps"


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["pepcrl", "a-mvp", "b-mvp"])
def test_train_on_sumo_grid3x3(algo: str, tmp_path: Path) -> None:
    net = RoadNetwork.from_file(MAPS / "grid3x3.net.xml")
    sc = Scenario(n_pursuers=6, n_evaders=3)

    def factory() -> PursuitWorld:
        return PursuitWorld(net, sc, SimConfig(max_steps=60), n_background=40)

    res = train(
        factory,
        train_cfg=TrainConfig(algo=algo, epochs=4, max_cap=12, updates_per_epoch=3),
        dqn_cfg=DQNConfig(batch_size=16),
        pn_cfg=PNConfig(personal_set_size=4),
        cognition_cfg=CognitionConfig(),
        checkpoint_dir=tmp_path,
    )
    assert [u.epoch for u in res.updates] == [2, 3]
    for u in res.updates:
        assert u.pn_scores.shape == (6, 12)
        assert np.isfinite(u.dqn_loss).all()
    assert res.learner.buffer.nbytes < 2_000_000
    policy = load_policy(res.checkpoints[-1][1][0].path.parent)
    env = factory()
    try:
        summaries = evaluate(env, policy, episodes=1, seed=1, algo=algo)
    finally:
        env.close()
    assert summaries[0].steps > 0
