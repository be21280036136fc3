"""`retrain RUN... --out DIR`: G from logs, the offline PN trainer and the offline DQN learner."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from pepcrl_tools.agents.checkpoint import file_sha256
from pepcrl_tools.agents.networks import select_targets
from pepcrl_tools.cli.main import app
from pepcrl_tools.offline.dqn import OfflineConfig, plan_updates
from pepcrl_tools.offline.logs import last_frame_targets, open_logged
from pepcrl_tools.offline.pn_fit import baseline_mse, split
from recorders import open_run

runner = CliRunner()
torch.set_num_threads(1)

TINY = ["--map", "tiny", "--scenario", "P3-E1", "--seed", "1"]


def _invoke(*args: str):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("offline")
    res = _invoke("record", *TINY, "--algo", "greedy", "--episodes", "6", "--max-steps", "60",
                  "--out", root / "greedy")  # fmt: skip
    assert res.exit_code == 0, res.output
    res = _invoke("record", *TINY, "--algo", "pepcrl", "--epochs", "3", "--max-steps", "60",
                  "--updates-per-epoch", "5", "--max-cap", "6",
                  "--out", root / "pepcrl")  # fmt: skip
    assert res.exit_code == 0, res.output
    return {"greedy": root / "greedy", "pepcrl": root / "pepcrl"}


def test_retrain_greedy_and_pepcrl_gives_a_checkpoint_record_can_run(logs, tmp_path):
    out = tmp_path / "offline"
    res = _invoke("retrain", logs["greedy"], logs["pepcrl"], "--out", out, "--capacity", "9",
                  "--gradient-steps", "3", "--checkpoint-every", "2",
                  "--pn-epochs", "5")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "offline PN: fitted on" in res.output and "mean-Δr predictor" in res.output
    def strict(token: str) -> None:
        raise AssertionError(f"retrain.json holds {token}, which JSON does not allow")

    summary = json.loads((out / "retrain.json").read_text(), parse_constant=strict)
    n_eps = 6 + 9  # greedy episodes + the training run's 6 train and 3 test episodes
    assert summary["episodes_read"] == n_eps and summary["capacity"] == 9
    assert summary["updates"] == plan_updates(n_eps, 3, 9, OfflineConfig()) > 0
    fit = summary["pn_fit"]
    assert fit["n_train"] + fit["n_heldout"] == 2 and np.isfinite(fit["baseline_mse"])
    # its own training is recorded like an online run's
    run = open_run(out)
    ups = list(run.updates())
    assert len(ups) == 3 * summary["updates"]
    assert all(u.pn_scores.shape == (9,) and np.isfinite(u.pn_scores).all() for u in ups)
    ck = list(run.checkpoints())
    assert {c.epoch for c in ck} == set(summary["checkpoints"])
    for c in ck:
        assert file_sha256(Path(c.path)) == c.sha256
    assert run.manifest["kind"] == "retrain" and run.manifest["algo"] == "pepcrl"
    # and the checkpoint runs in `record --checkpoint`
    res = _invoke("record", "--checkpoint", out, "--episodes", "2", *TINY, "--max-steps", "40",
                  "--out", tmp_path / "eval")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert [e.kind for e in open_run(tmp_path / "eval").episodes] == ["eval", "eval"]


def test_uniform_sampling_is_a_mvp_with_unit_weights(logs, tmp_path):
    out = tmp_path / "uniform"
    res = _invoke("retrain", logs["greedy"], "--out", out, "--sampling", "uniform",
                  "--capacity", "6", "--gradient-steps", "2", "--pn-epochs", "0")  # fmt: skip
    assert res.exit_code == 0, res.output
    ups = list(open_run(out).updates())
    assert ups and all(np.isnan(u.pn_scores).all() for u in ups)
    assert all(np.allclose(u.sampling_probs, 1 / 6) and np.all(u.is_weights == 1) for u in ups)
    assert open_run(out).manifest["algo"] == "a-mvp"


def test_a_truncated_file_uses_every_complete_episode_and_names_the_skipped_one(logs, tmp_path):
    from test_retrain_replay import cut_inside_second_episode

    cut = tmp_path / "cut"
    shutil.copytree(logs["greedy"], cut)
    cut_inside_second_episode(cut / "part-00000.mcap", kind="eval")
    lr = open_logged(cut)
    assert len(lr.refs) == 1
    res = _invoke("retrain", cut, "--out", tmp_path / "o", "--capacity", "3",
                  "--gradient-steps", "1", "--sampling", "uniform")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "warning: skipped:" in res.output and "partial episode 1" in res.output
    assert json.loads((tmp_path / "o" / "retrain.json").read_text())["episodes_read"] == 1


def test_no_usable_episode_is_exit_2_with_one_line(logs, tmp_path):
    cut = tmp_path / "cut"
    shutil.copytree(logs["greedy"], cut)
    part = cut / "part-00000.mcap"
    part.write_bytes(part.read_bytes()[:2000])
    res = _invoke("retrain", cut, "--out", tmp_path / "o")
    assert res.exit_code == 2
    errors = [line for line in res.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "no usable episode" in errors[0]
    assert not (tmp_path / "o").exists()
    res = _invoke("retrain", tmp_path / "missing", "--out", tmp_path / "o")
    assert res.exit_code == 2 and "no such run" in res.output


def test_g_stays_bounded_by_its_capacity(logs, tmp_path):
    outs = []
    for passes in (1, 3):
        out = tmp_path / f"p{passes}"
        res = _invoke("retrain", logs["greedy"], "--out", out, "--capacity", "6", "--passes",
                      passes, "--gradient-steps", "1", "--sampling", "uniform")  # fmt: skip
        assert res.exit_code == 0, res.output
        outs.append(json.loads((out / "retrain.json").read_text()))
    assert outs[1]["episodes_read"] == 3 * outs[0]["episodes_read"]
    # G holds two episodes (6 experiences of 3 pursuers) whatever the number read
    assert outs[1]["buffer_peak_bytes"] < 2 * outs[0]["buffer_peak_bytes"]


def test_last_frame_targets_follow_the_policy_argmax_and_ties():
    class D:
        pass

    d = D()
    d.evader_captured = np.array([[False, False, False], [True, False, False]])
    d.pursuer_lane = np.zeros((2, 2), np.int32)
    d.attention = np.array(
        [[[0.2, 0.4, 0.4], [0.5, 0.3, 0.2]], [[0.6, 0.2, 0.2], [0.1, 0.1, 0.8]]], np.float32
    )
    for t in range(2):
        want = select_targets(d.attention[t], d.evader_captured[t])
        assert np.array_equal(last_frame_targets(d, t), want)
    assert last_frame_targets(d, 0).tolist() == [1, 0]  # the first maximum on a tie
    assert last_frame_targets(d, 1).tolist() == [1, 2]  # a captured evader is never a target
    d.evader_captured = np.array([[True, True, True]] * 2)
    assert last_frame_targets(d, 0).tolist() == [-1, -1]


def test_last_frame_targets_without_attention_keep_a_free_logged_target():
    class D:
        pass

    d = D()
    d.attention = None
    d.evader_captured = np.array([[True, False]])
    d.pursuer_lane = np.zeros((1, 2), np.int32)
    d.pursuer_target = np.array([[0, 1]], np.int8)
    d.pursuer_xy = np.array([[[0.0, 0.0], [10.0, 0.0]]], np.float32)
    d.evader_xy = np.array([[[1.0, 0.0], [50.0, 0.0]]], np.float32)
    assert last_frame_targets(d, 0).tolist() == [1, 1]


def test_pn_baseline_mse_and_split_by_hand():
    from pepcrl_tools.agents.offline import PNTriple

    def triple(dr):
        return PNTriple(epoch=0, theta_NP=np.zeros((2, 1), np.float32),
                        feats_RF=np.zeros((1, 1), np.float32), seg_R=np.zeros(1, np.int64),
                        n_unique=1, pair_index_NK=np.zeros((2, 3), np.int64),
                        delta_r=np.array(dr, np.float64))  # fmt: skip

    ts = [triple([1.0, 3.0]), triple([0.0, -2.0])]
    # predicting 1: ((0,2)^2 mean = 2, (1,3)^2 mean = 5) -> 3.5
    assert baseline_mse(ts, 1.0, 1.0) == pytest.approx(3.5)
    assert baseline_mse(ts, 1.0, 2.0) == pytest.approx(14.0)
    tr, ho = split(8, 0.25, 0)
    assert len(ho) == 2 and len(tr) == 6 and set(tr) | set(ho) == set(range(8))
    assert split(1, 0.25, 0)[1].size == 0


def test_bench_retrain_reports_peak_rss_per_run(logs):
    res = _invoke("bench", "retrain", logs["greedy"], logs["greedy"], "--capacity", "6",
                  "--episodes-per-update", "3", "--gradient-steps", "1")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "peak RSS" in res.output and "target <= 1.5x" in res.output


@pytest.mark.slow
def test_peak_rss_over_1000_episodes_is_within_1_5x_of_100(tmp_path):
    from pepcrl_tools.bench.retrain import TARGET_RATIO, run

    runs = []
    for n in (100, 1000):
        out = tmp_path / f"g{n}"
        res = _invoke("record", *TINY, "--algo", "greedy", "--episodes", n, "--max-steps", "100",
                      "--workers", "2", "--out", out)  # fmt: skip
        assert res.exit_code == 0, res.output
        runs.append(out)
    small, large = run(runs)
    assert (small.episodes_read, large.episodes_read) == (100, 1000)
    assert large.peak_rss_bytes <= TARGET_RATIO * small.peak_rss_bytes
