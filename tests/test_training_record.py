"""`record --algo pepcrl|a-mvp|b-mvp --epochs E`: what a training run holds."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from pepcrl_tools.agents.checkpoint import file_sha256
from pepcrl_tools.cli.main import app
from recorders import open_run

runner = CliRunner()


def _train(out, algo="pepcrl", seed=1, epochs=3):
    res = runner.invoke(
        app,
        [
            "record",
            "--map",
            "tiny",
            "--scenario",
            "P3-E1",
            "--algo",
            algo,
            "--epochs",
            str(epochs),
            "--seed",
            str(seed),
            "--max-steps",
            "60",
            "--updates-per-epoch",
            "5",
            "--max-cap",  # N x episodes per epoch: G full after epoch 0
            "6",
            "--out",
            str(out),
        ],
    )
    assert res.exit_code == 0, res.output
    return open_run(out)


@pytest.fixture(scope="module")
def pepcrl_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("t") / "pepcrl"
    return out, _train(out)


def test_training_run_holds_episodes_attention_and_features(pepcrl_run):
    out, run = pepcrl_run
    kinds = [e.kind for e in run.episodes]
    assert kinds.count("train") == 3 * 2 and kinds.count("test") == 3
    for ref in run.episodes:
        data = run.load_episode(ref)
        assert data.attention is not None and data.feature is not None and data.q_values is not None
        # every frame carries W_g (N x M) and F: nothing missing
        assert not np.isnan(data.attention).any() and not np.isnan(data.feature).any()
        assert data.attention.shape == (ref.steps + 1, 3, 1)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["train_config"]["algo"] == "pepcrl" and "pn_config" in manifest


def test_updates_score_every_entry_of_g_for_every_agent(pepcrl_run):
    _, run = pepcrl_run
    updates = list(run.updates())
    assert updates, "G fills after epoch 0, so epochs 1 and 2 update"
    cap = 3 * 2  # default max_cap: N x episodes per epoch
    by_epoch: dict[int, set[int]] = {}
    for u in updates:
        by_epoch.setdefault(u.epoch, set()).add(u.agent)
        assert u.pn_scores.shape == (cap,) and np.isfinite(u.pn_scores).all()
        assert u.sampling_probs.shape == (cap,) and u.sampling_probs.sum() == pytest.approx(
            1, abs=1e-5
        )
        assert len(u.chosen_ids) == len(u.is_weights) > 0
    assert by_epoch == {1: {0, 1, 2}, 2: {0, 1, 2}}
    assert [p.epoch for p in run.pn_updates()] == [1, 2]
    # the W_g target loss is logged apart; with one evader there is nothing to choose
    assert all(u.target_loss == 0 for u in updates)


def test_logged_checkpoint_hashes_match_the_files(pepcrl_run):
    out, run = pepcrl_run
    records = list(run.checkpoints())
    assert {r.epoch for r in records} == {0, 1, 2}
    for r in records:
        assert file_sha256(out / r.path if not r.path.startswith("/") else r.path) == r.sha256


def test_same_seed_same_run(pepcrl_run, tmp_path):
    out, run = pepcrl_run
    again = _train(tmp_path / "again")
    a = {(r.epoch, r.agent): r.sha256 for r in run.checkpoints()}
    b = {(r.epoch, r.agent): r.sha256 for r in again.checkpoints()}
    assert a == b
    for x, y in zip(run.episodes, again.episodes, strict=True):
        dx, dy = run.load_episode(x), again.load_episode(y)
        for name in (
            "pursuer_xy",
            "pursuer_action",
            "pursuer_reward",
            "attention",
            "q_values",
            "bv",
        ):
            np.testing.assert_array_equal(getattr(dx, name), getattr(dy, name), err_msg=name)
    other = _train(tmp_path / "other", seed=2)
    c = {(r.epoch, r.agent): r.sha256 for r in other.checkpoints()}
    assert c != a


@pytest.mark.parametrize("algo", ["a-mvp", "b-mvp"])
def test_ablations(tmp_path, algo):
    run = _train(tmp_path / algo, algo=algo)
    updates = list(run.updates())
    assert updates
    agents = {r.agent for r in run.checkpoints()}
    if algo == "a-mvp":  # no PN: uniform sampling, no PN scores, no PN checkpoint
        assert all(np.isnan(u.pn_scores).all() for u in updates)
        # uniform over the entries the agent may draw (its own: PNConfig.personal_pool)
        drawn = [u.sampling_probs[u.sampling_probs > 0] for u in updates]
        assert all(np.allclose(p, p[0]) and np.isclose(p.sum(), 1.0) for p in drawn)
        assert -1 not in agents and not list(run.pn_updates())
    else:  # no attention: W_g is the one-hot of the nearest target, nothing to train
        assert all(u.target_loss == 0 for u in updates)
        data = run.load_episode(run.episodes[0])
        assert set(np.unique(data.attention)) <= {0.0, 1.0}
        assert -1 in agents


def _kill_when_epoch_begins(out, args, epoch: int) -> None:
    """Run ``record ARGS --out OUT`` and SIGKILL it as soon as ``epoch`` begins."""
    import os
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "pepcrl_tools.cli.main", "record", *args, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    try:
        # logs rotate at every epoch: part file K appears when epoch K begins
        while not (out / f"part-{epoch:05d}.mcap").exists():
            assert proc.poll() is None, f"training ended before epoch {epoch}"
            assert time.time() < deadline
            time.sleep(0.01)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()


def _resumed_is_fresh(out, fresh_out, args) -> None:
    res = runner.invoke(app, ["record", *args, "--out", str(out), "--resume"])
    assert res.exit_code == 0, res.output
    resumed = open_run(out)
    fresh = _train_args(fresh_out, args)
    key = lambda r: [(e.episode_id, e.epoch, e.kind, e.seed, e.steps) for e in r.episodes]  # noqa: E731
    assert key(resumed) == key(fresh)  # no duplicated, missing or different episode
    assert len({e.episode_id for e in resumed.episodes}) == len(resumed.episodes)
    hashes = lambda r: {(c.epoch, c.agent): c.sha256 for c in r.checkpoints()}  # noqa: E731
    assert hashes(resumed) == hashes(fresh)
    assert not resumed.problems  # the cut file was set aside under superseded/


_TINY_TRAINING = ["--map", "tiny", "--scenario", "P3-E1", "--algo", "pepcrl", "--seed", "4",
                  "--max-steps", "150", "--updates-per-epoch", "20"]  # fmt: skip


def test_sigkill_in_epoch_3_then_resume(tmp_path):
    args = [*_TINY_TRAINING, "--epochs", "5"]
    out = tmp_path / "killed"
    _kill_when_epoch_begins(out, args, 3)
    assert not (out / "checkpoints" / "epoch_00004").exists()
    _resumed_is_fresh(out, tmp_path / "fresh", args)


def test_resume_with_sparse_checkpoints_goes_back_to_the_last_checkpointed_epoch(tmp_path):
    """With ``train.checkpoint_every`` 3, sets are saved after epochs 0, 2 and 5 only; a
    run killed as epoch 5 begins resumes from epoch 2 (the resume states of epochs 3 and
    4 have no logged checkpoints to be checked against, so they are not kept), and ends
    as the uninterrupted run."""
    args = [*_TINY_TRAINING, "--epochs", "6", "--set", "train.checkpoint_every=3"]
    out = tmp_path / "killed"
    _kill_when_epoch_begins(out, args, 5)
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "epoch_00000", "epoch_00002"
    ]  # fmt: skip
    assert sorted(p.name for p in (out / "resume").glob("epoch_*.pt")) == [
        "epoch_00000.pt", "epoch_00002.pt"
    ]  # fmt: skip
    _resumed_is_fresh(out, tmp_path / "fresh", args)
    sets = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert sets == ["epoch_00000", "epoch_00002", "epoch_00005"]


def _train_args(out, args):
    res = runner.invoke(app, ["record", *args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    return open_run(out)


def _train_with(out, workers: int):
    res = runner.invoke(
        app,
        ["record", "--map", "tiny", "--scenario", "P3-E1", "--algo", "pepcrl", "--epochs", "3",
         "--seed", "4", "--max-steps", "60", "--updates-per-epoch", "5", "--max-cap", "6",
         "--episodes-per-epoch", "3", "--test-episodes", "2", "--workers", str(workers),
         "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    return open_run(out)


def _messages(run_dir):
    from mcap.reader import make_reader

    out = []
    for path in sorted(run_dir.rglob("*.mcap")):
        with open(path, "rb") as fh:
            for _schema, channel, msg in make_reader(fh).iter_messages(log_time_order=False):
                # an episode's meta names the run folder and its summary holds its wall
                # time; every other message is compared whole, the folder's path aside
                data = b"" if channel.topic.endswith(("/meta", "/summary")) else msg.data
                data = data.replace(str(run_dir).encode(), b"RUN")
                out.append((path.name, channel.topic, msg.log_time, data))
    assert out
    return out


def test_training_with_two_workers_is_the_same_run(tmp_path):
    """An epoch's episodes on 2 processes: the same episodes, updates and checkpoints."""
    one = _train_with(tmp_path / "w1", 1)
    two = _train_with(tmp_path / "w2", 2)
    a = {(r.epoch, r.agent): r.sha256 for r in one.checkpoints()}
    b = {(r.epoch, r.agent): r.sha256 for r in two.checkpoints()}
    assert a == b and len(a) == 3 * 5  # 3 epochs x (3 pursuers, cognition, PN)
    ua, ub = list(one.updates()), list(two.updates())
    assert ua and len(ua) == len(ub)
    for x, y in zip(ua, ub, strict=True):
        np.testing.assert_array_equal(x.chosen_ids, y.chosen_ids)
        assert x.dqn_loss == y.dqn_loss
    assert [(e.kind, e.seed, e.epoch, e.steps) for e in one.episodes] == [
        (e.kind, e.seed, e.epoch, e.steps) for e in two.episodes
    ]
    assert [e.kind for e in one.episodes].count("test") == 3 * 2
    # the log holds the same messages in the same order, though with workers an epoch's
    # test episodes play while the next update is computed
    assert _messages(tmp_path / "w1") == _messages(tmp_path / "w2")
    for x, y in zip(one.episodes, two.episodes, strict=True):
        dx, dy = one.load_episode(x), two.load_episode(y)
        for name in ("pursuer_xy", "pursuer_action", "pursuer_reward", "attention", "q_values",
                     "feature", "bv"):  # fmt: skip
            np.testing.assert_array_equal(getattr(dx, name), getattr(dy, name), err_msg=name)
