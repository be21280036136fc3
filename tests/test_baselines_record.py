"""`record --algo BASELINE --epochs 3` on the tiny map: the log holds the baseline's
per-step outputs, learner updates, losses and checkpoint hashes; `retrain --replay`
reproduces it bit for bit; `record --checkpoint` evaluates it; `inspect` and `view` show
it (SUMO, 6 to 15 s each)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from pepcrl_tools.agents import registry
from pepcrl_tools.agents.checkpoint import file_sha256
from pepcrl_tools.cli.main import app
from recorders import open_run

runner = CliRunner()

# what each baseline writes per step: Q-values, action probabilities, values
OUTPUTS = {
    "dqn": ("q_values", "values"),
    "ppo": ("action_probs", "values"),
    "ddpg": ("q_values", "action_probs", "values"),
    "maddpg": ("q_values", "action_probs", "values"),
    "td3-dmap": ("q_values", "action_probs", "values"),
    "t3omvp": ("q_values", "values"),
}
ACTORS = ("ppo", "ddpg", "maddpg", "td3-dmap")


# DQN runs in the default suite (~6 s); the other five are marked slow (`make test-all`)
@pytest.mark.parametrize(
    "algo",
    [a if a == "dqn" else pytest.param(a, marks=pytest.mark.slow) for a in registry.BASELINES],
)
def test_record_replay_and_evaluate(algo, tmp_path):
    out = tmp_path / algo
    res = runner.invoke(app, ["record", "--map", "tiny", "--scenario", "P3-E1", "--algo", algo,
                              "--epochs", "3", "--seed", "1", "--max-steps", "60",
                              "--updates-per-epoch", "5", "--max-cap", "6",  # G full at epoch 1
                              "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    run = open_run(out)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["train_config"]["algo"] == algo and "algo_config" in manifest
    for ref in run.episodes:
        data = run.load_episode(ref)
        for key in OUTPUTS[algo]:
            arr = getattr(data, key)
            assert arr is not None, key
            assert np.isfinite(arr[:-1]).all(), key  # every decided frame has it
        if data.action_probs is not None:
            np.testing.assert_allclose(data.action_probs[:-1].sum(axis=2), 1.0, atol=1e-5)
    if algo == "td3-dmap":  # the curriculum: 20 m at epoch 0, down to 5 m half-way
        d = {(r.epoch, r.kind): r.extra.get("capture_distance") for r in run.episodes}
        assert d[(0, "train")] == 20.0 and d[(2, "train")] == 5.0 and d[(0, "test")] is None
    updates = list(run.updates())
    assert {u.epoch for u in updates} == {1, 2} and {u.agent for u in updates} == {0, 1, 2}
    for u in updates:
        assert np.isfinite(u.dqn_loss) and u.dqn_loss >= 0.0
        assert (u.actor_loss != 0.0) == (algo in ACTORS)
    ckpts = list(run.checkpoints())
    assert {c.epoch for c in ckpts} == {0, 1, 2}
    for c in ckpts:
        assert file_sha256(Path(c.path)) == c.sha256

    rep = tmp_path / "replayed"
    res = runner.invoke(app, ["retrain", str(out), "--replay", "--out", str(rep)])
    assert res.exit_code == 0, res.output
    report = json.loads((rep / "replay.json").read_text())
    assert report["reproduced"] and report["checkpoint_files_checked"] == len(ckpts)
    assert report["updates_checked"] == len(updates)
    for d in sorted((out / "checkpoints").iterdir()):
        for f in sorted(d.iterdir()):
            assert (rep / "checkpoints" / d.name / f.name).read_bytes() == f.read_bytes()

    # inspect and view show the baseline's outputs and update figures
    res = runner.invoke(app, ["inspect", str(out), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert set(OUTPUTS[algo]) <= set(info["policy_outputs"])
    assert [r["epoch"] for r in info["learner_updates"]] == [1, 2]
    assert all((r["actor_loss"] != 0.0) == (algo in ACTORS) for r in info["learner_updates"])
    res = runner.invoke(app, ["inspect", str(out)])
    assert res.exit_code == 0 and "learner updates" in res.output and "per-step" in res.output
    test_ep = next(r for r in run.episodes if r.kind == "test" and r.epoch == 1)
    rrd = tmp_path / "ep.rrd"
    res = runner.invoke(app, ["view", str(out), "--episode", str(test_ep.episode_id),
                              "--save", str(rrd)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert rrd.stat().st_size > 0 and "learner updates" in res.output

    ev = tmp_path / "eval"
    res = runner.invoke(app, ["record", "--map", "tiny", "--scenario", "P3-E1", "--checkpoint",
                              str(out), "--episodes", "2", "--seed", "7", "--max-steps", "60",
                              "--out", str(ev)])  # fmt: skip
    assert res.exit_code == 0, res.output
    er = open_run(ev)
    assert [r.algo for r in er.episodes] == [algo, algo] and {r.kind for r in er.episodes} == {
        "eval"
    }
    data = er.load_episode(er.episodes[0])
    for key in OUTPUTS[algo]:
        assert getattr(data, key) is not None, key
