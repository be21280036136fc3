"""Short runs must not mislead: a training run that made no learner update says so and
why, its evaluation is marked in every report row, and ``report --learning K`` warns
when the first and last windows share epochs."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from pepcrl_tools.agents.config import TrainConfig
from pepcrl_tools.agents.train import first_update_epoch, learner_updates_through
from pepcrl_tools.cli.main import app
from pepcrl_tools.sim.config import ConfigError

runner = CliRunner()
TINY = ["--map", "tiny", "--scenario", "P3-E1", "--max-steps", "40", "--seed", "1"]


def test_update_schedule_from_the_config():
    cfg = TrainConfig(max_cap=60, episodes_per_epoch=2, epochs=10)
    assert first_update_epoch(cfg, 6) == 5  # 12 entries per epoch: full after epochs 0-4
    assert [learner_updates_through(cfg, 6, e) for e in (0, 4, 5, 9)] == [0, 0, 1, 5]
    assert first_update_epoch(TrainConfig(max_cap=61, episodes_per_epoch=2), 6) == 6
    # train.learn_start: Algorithm 1 starts once G holds that many entries
    early = TrainConfig(max_cap=240, learn_start=60, episodes_per_epoch=2, epochs=40)
    assert first_update_epoch(early, 6) == 5
    assert learner_updates_through(early, 6, 39) == 35
    assert first_update_epoch(TrainConfig(max_cap=240, episodes_per_epoch=2), 6) == 20
    with pytest.raises(ConfigError, match="learn_start"):
        TrainConfig(max_cap=240, learn_start=241)


def test_a_run_without_updates_says_so_and_its_evaluation_is_marked(tmp_path):
    run = tmp_path / "short"
    res = runner.invoke(
        app,
        ["record", *TINY, "--algo", "pepcrl", "--epochs", "2", "--max-cap", "30",
         "--updates-per-epoch", "2", "--test-episodes", "1", "--out", str(run)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    # 3 pursuers x 2 episodes per epoch: 30 entries after 5 epochs
    assert "0 learner updates in 2 epochs: G fills with --max-cap 30 at epoch 5" in text
    assert "untrained" in text
    ev = tmp_path / "eval"
    res = runner.invoke(
        app, ["record", *TINY, "--checkpoint", str(run), "--episodes", "2", "--out", str(ev)]
    )
    assert res.exit_code == 0, res.output
    manifest = json.loads((ev / "manifest.json").read_text())
    assert manifest["checkpoint_updates"] == 0 and manifest["checkpoint_epoch"] == 1
    res = runner.invoke(app, ["report", str(ev), "--format", "csv", "--no-cache"])
    assert res.exit_code == 0, res.output
    rows = [ln for ln in res.output.splitlines() if ln.startswith("pepcrl")]
    assert rows and all(ln.startswith("pepcrl (0 updates)") for ln in rows), res.output
    # the overlap warning: 2 epochs cannot hold two windows of 2
    res = runner.invoke(app, ["report", str(run), "--learning", "2", "--no-cache"])
    assert res.exit_code == 0, res.output
    assert "2 epochs, so the first and last 2 overlap" in " ".join(res.output.split())


def test_a_run_with_updates_counts_them(tmp_path):
    run = tmp_path / "long"
    res = runner.invoke(
        app,
        ["record", *TINY, "--algo", "a-mvp", "--epochs", "3", "--max-cap", "6",
         "--updates-per-epoch", "2", "--test-episodes", "0", "--out", str(run)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    assert "(2 learner updates, 4 gradient steps per agent)" in text, text
    ev = tmp_path / "eval"
    res = runner.invoke(
        app, ["record", *TINY, "--checkpoint", str(run), "--episodes", "1", "--out", str(ev)]
    )
    assert res.exit_code == 0, res.output
    assert json.loads((ev / "manifest.json").read_text())["checkpoint_updates"] == 2
    res = runner.invoke(app, ["report", str(ev), "--format", "csv", "--no-cache"])
    assert "(0 updates)" not in res.output and "a-mvp" in res.output
