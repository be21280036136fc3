"""What Algorithm 2's loop plays each epoch, by hand (issue 12, must-show 6: session 10's
mutmut survivors in ``agents/train``): training episodes explore at the epoch's ε with
their own RNG streams and the learner's curriculum capture distance, test episodes are
greedy at the world's own distance, tests come every ``eval_every`` epochs and
checkpoints every ``checkpoint_every`` (and after epoch 0 and the last), and episode numbers run on
across epochs."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from test_baselines import small_spec

from pepcrl_tools.agents.train import NullRecorder, episode_seed, train
from pepcrl_tools.testing.fake_world import CountingFakeWorld

pytestmark = pytest.mark.usefixtures("one_torch_thread")


class CurriculumWorld(CountingFakeWorld):
    """The fake world with a capture distance to set, as PursuitWorld has (it records
    each setting instead of using it)."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.config = SimpleNamespace(capture_distance=7.5)
        self.settings: list[float | None] = []

    def set_capture_distance(self, d: float | None) -> None:
        self.settings.append(d)


class Log(NullRecorder):
    def __init__(self) -> None:
        self.metas: list = []
        self.explored: list[int] = []
        self.checkpoints: list[int] = []

    def on_episode_start(self, meta) -> None:
        self.metas.append(meta)
        self.explored.append(0)

    def on_step(self, frame, decision) -> None:
        self.explored[-1] += int(np.asarray(decision.explored).sum())

    def on_checkpoint(self, epoch: int, agent: str, sha256: str, path: Path) -> None:
        self.checkpoints.append(epoch)


@pytest.mark.parametrize("algo", ["dqn", "td3-dmap"])
def test_each_epoch_plays_exploring_training_and_greedy_test_episodes_on_schedule(
    algo, tmp_path
):
    worlds: list[CurriculumWorld] = []

    def factory() -> CurriculumWorld:
        worlds.append(CurriculumWorld(max_steps=14))
        return worlds[-1]

    spec = small_spec(algo, CurriculumWorld(), epochs=6, eval_every=3, eval_episodes=1,
                      episodes_per_epoch=2, checkpoint_every=4)  # fmt: skip
    log = Log()
    res = train(
        factory, train_cfg=spec.train, dqn_cfg=spec.dqn, pn_cfg=spec.pn,
        cognition_cfg=spec.cognition, algo_cfg=spec.algo_cfg, recorder=log,
        checkpoint_dir=tmp_path,
    )  # fmt: skip
    (world,) = worlds
    learner = res.learner
    schedule = getattr(learner, "capture_distance", None)
    kinds = [(m.epoch, m.kind) for m in log.metas]
    want = []
    for e in range(6):
        want += [(e, "train")] * 2 + ([(e, "eval")] if e % 3 == 2 else [])
    assert kinds == want  # tests after epochs 2 and 5
    assert [m.episode for m in log.metas] == list(range(len(want)))
    assert [e for e, _ in res.eval_summaries] == [2, 5]
    assert sorted(set(log.checkpoints)) == [0, 3, 5]  # untrained, every 4th epoch, the last
    for meta, explored in zip(log.metas, log.explored, strict=True):
        key = (meta.epoch, meta.kind)
        index = sum(1 for m in log.metas[: meta.episode] if (m.epoch, m.kind) == key)
        assert meta.seed == episode_seed(spec.train.seed, meta.kind, meta.epoch, index)
        if meta.kind == "train":
            assert meta.epsilon == spec.dqn.epsilon(meta.epoch) > 0
            want_d = None if schedule is None else schedule(meta.epoch, 7.5)
            assert meta.capture_distance == want_d
        else:
            assert meta.epsilon == 0.0 and meta.capture_distance is None and explored == 0
    train_explored = [x for m, x in zip(log.metas, log.explored, strict=True) if m.kind == "train"]
    assert train_explored[0] > 0  # ε near 1 at first: the training turns are explored
    # the world is told each episode's distance: the curriculum's in training, its own
    # (None) in the tests
    assert world.settings == [m.capture_distance for m in log.metas]
    if schedule is not None:
        assert len({m.capture_distance for m in log.metas if m.kind == "train"}) > 1
