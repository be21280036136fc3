"""Third-party tools accept our logs (the ``rerun`` CLI), and the ``inspect`` verb."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from test_recorders import NET, record_run, write_episode
from typer.testing import CliRunner

from pepcrl_tools.cli.main import app
from recorders import SCHEMA_VERSION, RunWriter

RERUN = Path(sys.executable).with_name("rerun")


def _rerun_env(tmp: Path) -> dict[str, str]:
    # CI=1 turns Rerun's analytics off (no consent prompt, nothing sent); its config
    # goes to a private folder so the test never depends on the user's settings.
    return dict(os.environ, CI="1", XDG_CONFIG_HOME=str(tmp / "cfg"), XDG_DATA_HOME=str(tmp / "d"),
                RUST_LOG="warn")  # fmt: skip


def _rerun(args: list[str], tmp: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(RERUN), *args], capture_output=True, text=True, timeout=120,
                          env=_rerun_env(tmp), stdin=subprocess.DEVNULL)  # fmt: skip


@pytest.mark.skipif(not RERUN.exists() and shutil.which("rerun") is None, reason="no rerun CLI")
def test_rerun_mcap_info_check_and_convert_accept_every_file(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    with RunWriter(run_dir, manifest={}, net_xml=NET, fsync=False, rotate_bytes=30_000) as w:
        for k in range(4):
            write_episode(w, k)
            w.write_update(update=k, agent=0, pn_scores=np.ones(4), sampling_probs=np.ones(4) / 4,
                           chosen_ids=[0, 3], beta=0.5, is_weights=[1, 1], dqn_loss=0.1,
                           epsilon=0.1)  # fmt: skip
            w.write_pn_update(update=k, delta_r=np.zeros(6), pn_loss=0.2)
        w.write_checkpoint(epoch=0, agent=0, sha256="0" * 64, path="c.pt")
    files = sorted(run_dir.glob("*.mcap"))
    assert len(files) >= 2
    seen: set[str] = set()
    for f in files:
        info = _rerun(["mcap", "info", str(f)], tmp_path)
        assert info.returncode == 0 and "pepcrl" in info.stdout, info.stderr
        check = _rerun(["mcap", "check", str(f)], tmp_path)
        assert check.returncode == 0, check.stdout + check.stderr
        rows = [ln for ln in check.stdout.splitlines() if re.match(r"^\S+\s+\d+\s+\d+\s+/", ln)]
        assert rows and all(ln.split()[0] == "ok" for ln in rows), check.stdout
        seen.update(ln.split()[3] for ln in rows)
        out = tmp_path / f"{f.stem}.rrd"
        conv = _rerun(["mcap", "convert", str(f), "-o", str(out), "--application-id", "pepcrl"],
                      tmp_path)  # fmt: skip
        assert conv.returncode == 0, conv.stderr
        assert out.stat().st_size > 0
        verify = _rerun(["rrd", "verify", str(out)], tmp_path)
        assert verify.returncode == 0, verify.stdout + verify.stderr
    assert {"/episode/step", "/episode/policy", "/learner/update", "/learner/checkpoint"} <= seen


def test_inspect_lists_episodes_channels_and_problems(tmp_path: Path) -> None:
    record_run(tmp_path / "r", episodes=2)
    f = tmp_path / "r" / "part-00000.mcap"
    data = f.read_bytes()
    with open(f, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    steps1 = [c for c in chunks if c.message_end_time > c.message_start_time][1]
    cut = tmp_path / "cut" / "part-00000.mcap"
    cut.parent.mkdir()
    cut.write_bytes(data[: steps1.chunk_start_offset + steps1.chunk_length // 2])
    runner = CliRunner()
    result = runner.invoke(app, ["inspect", str(tmp_path / "r"), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert info["schema_version"] == SCHEMA_VERSION and info["problems"] == []
    assert [e["episode_id"] for e in info["episodes"]] == [0, 1]
    assert info["channels"]["/episode/step"]["messages"] == 62
    assert info["channels"]["/learner/update"]["messages"] == 2
    assert info["file_bytes_per_step"] > 0
    text = runner.invoke(app, ["inspect", str(cut)])
    assert text.exit_code == 0, text.output
    assert "partial episode 1 " in text.output and "truncated" in text.output
    assert "/episode/step" in text.output and f"schema {SCHEMA_VERSION}" in text.output


def test_inspect_bad_file_is_one_line_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 64)
    result = CliRunner().invoke(app, ["inspect", str(bad)])
    assert result.exit_code == 2
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "bad.mcap" in lines[0] and lines[0].startswith("error:")
