"""A sweep folder whose training runs were recorded under other `record` defaults than
today's is refused in one line: skipping those cells, or resuming them under their own
configs, would mix two settings in one Table III (session 14 changed the baselines'
replay defaults)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

from typer.testing import CliRunner

from pepcrl_tools.cli.main import app
from pepcrl_tools.recording.configs import command_configs, config_differences

runner = CliRunner()
SPEC = """
[grid]
maps = ["tiny"]
scenarios = ["P3-E1"]
algorithms = ["dqn"]
seeds = [4]
[world]
max_steps = 40
[train]
epochs = 2
updates_per_epoch = 2
[eval]
episodes = 2
"""
CELL = "tiny_P3-E1_dqn_swept_s4"
ARGS = ("record", "--map", "tiny", "--scenario", "P6-E3", "--algo", "dqn", "--epochs", "80",
        "--seed", "1", "--episodes-per-epoch", "2", "--updates-per-epoch", "100",
        "--test-episodes", "1")  # fmt: skip


def test_a_commands_configs_and_what_differs() -> None:
    today = command_configs(ARGS)
    assert today["train"].max_cap == 240 and today["train"].epochs == 80
    assert today["dqn"].eps_decay_epochs == 40 and today["algo"] is not None
    assert config_differences(today, command_configs(ARGS)) == []
    old = {**today, "train": dataclasses.replace(today["train"], max_cap=12, learn_start=0)}
    assert config_differences(old, today) == [
        "train.max_cap: 12 (the run) against 240 (today)",
        "train.learn_start: 0 (the run) against 60 (today)",
    ]
    # --set and --max-cap are read as record reads them
    got = command_configs((*ARGS, "--max-cap", "30", "--set", "dqn.lr=0.002"))
    assert got["train"].max_cap == 30 and got["train"].learn_start == 30
    assert got["dqn"].lr == 0.002


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_a_sweep_trained_under_other_defaults_is_refused_in_one_line(tmp_path: Path) -> None:
    spec = tmp_path / "dqn.toml"
    spec.write_text(SPEC)
    out = tmp_path / "sweep"
    res = runner.invoke(app, ["sweep", str(spec), "--out", str(out)])
    assert res.exit_code == 0, res.output
    # the runs recorded today read back as today's configs: nothing to do, no error
    res = runner.invoke(app, ["sweep", str(spec), "--out", str(out)])
    assert res.exit_code == 0 and "nothing to do" in res.output, res.output
    # the same cell as a sweep from before the shared replay defaults recorded it
    path = out / f"{CELL}.train" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["train_config"].update(max_cap=6, learn_start=0)
    path.write_text(json.dumps(manifest, indent=1))
    before = _digest(out)
    for extra in ([], ["--dry-run"]):
        res = runner.invoke(app, ["sweep", str(spec), "--out", str(out), *extra])
        assert res.exit_code == 2, res.output  # a user error
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in res.output, res.output
        assert f"cell {CELL} was trained with other settings" in lines[0]
        assert "train.max_cap: 6 (the run) against 240 (today), and 1 more" in lines[0]
        assert "use a new --out" in lines[0]
    assert _digest(out) == before  # nothing recorded is touched
