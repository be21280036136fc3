"""`pepcrl-tools sweep` running real cells: local processes against Ray (identical
checkpoints), a 2-node Ray cluster with separate temp folders, and a worker SIGKILLed
mid-cell, locally and on Ray, after which the cell's logs equal an uninterrupted run's.
All slow (each trains on the tiny map); the Ray ones skip when ray is not installed.
No test calls `ray stop`: it would kill every Ray process on the machine."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from pepcrl_tools.cli.main import app
from pepcrl_tools.sweep import driver
from pepcrl_tools.sweep.executors import RayExecutor, RayOptions, ray_available
from pepcrl_tools.sweep.spec import load_spec
from recorders import open_run

pytestmark = pytest.mark.slow
needs_ray = pytest.mark.skipif(not ray_available(), reason="ray is not installed (.[ray])")
ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "experiments" / "tiny.toml"
runner = CliRunner()

KILL_SPEC = """
[grid]
maps = ["tiny"]
scenarios = ["P3-E1"]
algorithms = ["pepcrl"]
seeds = [4]
[world]
max_steps = 150
[train]
epochs = 5
updates_per_epoch = 20
[eval]
episodes = 3
"""
CELL = "tiny_P3-E1_pepcrl_swept_s4"


@pytest.fixture(autouse=True)
def _no_ray_stats(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")


def sweep_cmd(*args: object) -> list[str]:
    return [sys.executable, "-m", "pepcrl_tools.cli.main", "sweep", *map(str, args)]


def cell_results(out: Path) -> dict[str, dict[str, Any]]:
    return {
        p.stem: json.loads(p.read_text())["result"]
        for p in sorted((out / driver.STATES).glob("*.json"))
    }


def log_key(run_dir: Path) -> tuple[Any, ...]:
    """What must be equal between two recordings of one run: every episode (id, epoch,
    kind, seed, steps, trajectories, actions, rewards) and every logged checkpoint hash."""
    run = open_run(run_dir)
    assert not run.problems, run.problems
    episodes = []
    for ref in run.episodes:
        data = run.load_episode(ref)
        arrays = tuple(
            hashlib.sha256(np.ascontiguousarray(getattr(data, name)).tobytes()).hexdigest()
            for name in ("pursuer_xy", "pursuer_action", "pursuer_reward")
        )
        episodes.append((ref.episode_id, ref.epoch, ref.kind, ref.seed, ref.steps, arrays))
    hashes = sorted((c.epoch, c.agent, c.sha256) for c in run.checkpoints())
    return tuple(episodes), tuple(hashes)


def test_real_greedy_sweep_runs_skips_and_extends(tmp_path: Path) -> None:
    spec_file = tmp_path / "greedy.toml"
    spec_file.write_text(KILL_SPEC.replace('["pepcrl"]', '["greedy"]'))
    out = tmp_path / "sweep"
    res = runner.invoke(app, ["sweep", str(spec_file), "--out", str(out)])
    assert res.exit_code == 0, res.output
    first = out / "tiny_P3-E1_greedy_swept_s4.eval"
    assert len(open_run(first).episodes) == 3
    before = log_key(first)
    stamp = (first / "manifest.json").stat().st_mtime_ns
    res = runner.invoke(app, ["sweep", str(spec_file), "--out", str(out), "--set",
                              'grid.algorithms=["greedy", "random"]'])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "extending" in res.output and "1 cells finished" in res.output
    assert log_key(first) == before and (first / "manifest.json").stat().st_mtime_ns == stamp
    assert len(open_run(out / "tiny_P3-E1_random_swept_s4.eval").episodes) == 3


@needs_ray
def test_tiny_local_and_ray_give_identical_cells(tmp_path: Path) -> None:
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    for out, extra in ((local, []), (on_ray, ["--ray", "auto"])):
        proc = subprocess.run(
            sweep_cmd(TINY, "--out", out, "--workers", 2, *extra),
            capture_output=True, text=True, timeout=900,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "3 cells finished, 0 failed" in proc.stdout
    a, b = cell_results(local), cell_results(on_ray)
    assert sorted(a) == sorted(b) == sorted(c.id for c in load_spec(TINY).cells())
    for cell_id in a:
        assert a[cell_id]["checkpoints"] == b[cell_id]["checkpoints"], cell_id
        assert b[cell_id]["node"] and not a[cell_id]["node"]
    assert a["tiny_P3-E1_pepcrl_swept_s4"]["checkpoints"]  # the learners have hashes
    for name in sorted(p.name for p in local.glob("*.train")) + sorted(
        p.name for p in local.glob("*.eval")
    ):
        assert log_key(local / name) == log_key(on_ray / name), name


@needs_ray
def test_two_node_cluster_with_separate_temp_folders(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ray.cluster_utils import Cluster

    # short paths (Ray's sockets live there); the cluster's address file goes to a
    # private folder, not the machine's /tmp/ray
    private = Path(tempfile.mkdtemp(prefix="pcr", dir="/tmp"))
    (private / "ray").mkdir()
    monkeypatch.setenv("RAY_TMPDIR", str(private))
    temps = [private / "n0", private / "n1"]
    cluster = Cluster(
        initialize_head=True,
        head_node_args={"num_cpus": 1, "temp_dir": str(temps[0]), "include_dashboard": False},
    )
    try:
        cluster.add_node(num_cpus=1, temp_dir=str(temps[1]))
        cluster.wait_for_nodes(timeout=120)
        spec = load_spec(TINY)
        out = tmp_path / "sweep"
        with RayExecutor(RayOptions(address=cluster.address, workers=2), sweep_id="two") as ex:
            outcome = driver.run_sweep(spec, out, ex)
    finally:
        cluster.shutdown()
    assert not outcome.failed and len(outcome.finished) == 3
    assert len({r.node for r in outcome.finished}) == 2  # both nodes ran cells
    for t in temps:  # each node's tasks worked in its own temp folder
        assert (t / "pepcrl-sweep" / "two").is_dir()
    for result in outcome.finished:
        cell = next(c for c in spec.cells() if c.id == result.id)
        folders = [out / f"{cell.id}.eval"] + ([out / f"{cell.id}.train"] if cell.learns else [])
        for folder in folders:
            run = open_run(folder)
            assert not run.problems and run.episodes
        if cell.learns:
            run = open_run(out / f"{cell.id}.train")
            last = max(c.epoch for c in run.checkpoints())
            assert last == cell.epochs - 1
            for c in run.checkpoints():  # every checkpoint file arrived byte for byte
                f = (
                    out
                    / f"{cell.id}.train"
                    / "checkpoints"
                    / Path(c.path).parent.name
                    / Path(c.path).name
                )
                assert hashlib.sha256(f.read_bytes()).hexdigest() == c.sha256
            assert result.checkpoints == {
                str(c.agent): c.sha256 for c in run.checkpoints() if c.epoch == last
            }
    import shutil

    shutil.rmtree(private, ignore_errors=True)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Any]:
    """The kill spec's cell recorded by plain `record` commands, never interrupted."""
    base = tmp_path_factory.mktemp("plain")
    spec_file = base / "kill.toml"
    spec_file.write_text(KILL_SPEC)
    (cell,) = load_spec(spec_file).cells()
    assert cell.train_args is not None
    train = base / "train"
    res = runner.invoke(app, [*cell.train_args, "--out", str(train)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(
        app, [*cell.eval_args, "--checkpoint", str(train), "--out", str(base / "eval")]
    )
    assert res.exit_code == 0, res.output
    return log_key(train), log_key(base / "eval")


def _record_children(marker: str) -> list[tuple[int, int, Path]]:
    """(pid, parent pid, --out) of the `record` processes whose --out ends with marker."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
            stat = (d / "stat").read_text()
        except OSError:
            continue
        args = [a.decode(errors="replace") for a in argv if a]
        if "pepcrl_tools.cli.main" in args and "record" in args and "--out" in args:
            out = Path(args[args.index("--out") + 1])
            if out.name.endswith(marker):
                ppid = int(stat.rsplit(")", 1)[1].split()[1])
                found.append((int(d.name), ppid, out))
    return found


def _kill_mid_cell(cmd: list[str], *, kill_parent: bool) -> subprocess.CompletedProcess[str]:
    """Start a sweep; once its training child logs epoch 3, SIGKILL that child (or its
    parent, the Ray worker); return the finished sweep."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 600
    killed = False
    try:
        while not killed:
            assert proc.poll() is None, "the sweep ended before the kill: " + (
                proc.stdout.read() if proc.stdout else ""
            )
            assert time.time() < deadline, "no training child reached epoch 3"
            for pid, ppid, out in _record_children(f"{CELL}.train"):
                if (out / "part-00003.mcap").exists():
                    os.kill(ppid if kill_parent else pid, signal.SIGKILL)
                    killed = True
                    break
            time.sleep(0.02)
        stdout, _ = proc.communicate(timeout=900)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(cmd, proc.returncode, stdout, "")


def _check_resumed(out: Path, uninterrupted: tuple[Any, Any]) -> None:
    train_log = (out / ".logs" / f"{CELL}.train.log").read_text()
    commands = [ln for ln in train_log.splitlines() if ln.startswith("$ record")]
    assert len(commands) == 2 and commands[1].endswith("--resume"), commands
    assert (out / f"{CELL}.train" / "superseded").is_dir()  # the cut epoch, set aside
    train_key, eval_key = uninterrupted
    assert log_key(out / f"{CELL}.train") == train_key
    assert log_key(out / f"{CELL}.eval") == eval_key


def test_sigkill_of_a_local_worker_mid_cell(tmp_path: Path, uninterrupted: tuple[Any, Any]) -> None:
    spec_file = tmp_path / "kill.toml"
    spec_file.write_text(KILL_SPEC)
    out = tmp_path / "sweep"
    done = _kill_mid_cell(sweep_cmd(spec_file, "--out", out), kill_parent=False)
    assert done.returncode == 0, done.stdout
    assert "1 cells finished, 0 failed" in done.stdout
    _check_resumed(out, uninterrupted)


@needs_ray
def test_sigkill_of_a_ray_worker_mid_cell(tmp_path: Path, uninterrupted: tuple[Any, Any]) -> None:
    spec_file = tmp_path / "kill.toml"
    spec_file.write_text(KILL_SPEC)
    out = tmp_path / "sweep"
    done = _kill_mid_cell(
        sweep_cmd(spec_file, "--out", out, "--ray", "auto", "--workers", 1), kill_parent=True
    )
    assert done.returncode == 0, done.stdout
    assert "1 cells finished, 0 failed" in done.stdout
    _check_resumed(out, uninterrupted)


def test_sigterm_stops_the_sweep_and_a_rerun_finishes_it(
    tmp_path: Path, uninterrupted: tuple[Any, Any]
) -> None:
    spec_file = tmp_path / "kill.toml"
    spec_file.write_text(KILL_SPEC)
    out = tmp_path / "sweep"
    proc = subprocess.Popen(sweep_cmd(spec_file, "--out", out), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)  # fmt: skip
    deadline = time.time() + 600
    try:
        while not (out / f"{CELL}.train" / "part-00002.mcap").exists():
            assert proc.poll() is None and time.time() < deadline
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        stdout, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 143, stdout
    time.sleep(1)
    assert not _record_children(f"{CELL}.train")  # its children stopped with it
    rows = driver.status(out)
    assert [(r.status, r.detail.startswith("interrupted")) for r in rows] == [("pending", True)]
    res = runner.invoke(app, ["sweep", str(spec_file), "--out", str(out)])
    assert res.exit_code == 0, res.output
    train_key, eval_key = uninterrupted
    assert log_key(out / f"{CELL}.train") == train_key
    assert log_key(out / f"{CELL}.eval") == eval_key


def test_one_training_evaluated_under_both_capture_rules(tmp_path: Path) -> None:
    spec_file = tmp_path / "both.toml"
    spec_file.write_text(
        KILL_SPEC.replace("epochs = 5", "epochs = 2") + 'capture = ["swept", "point"]\n'
    )
    out = tmp_path / "sweep"
    res = runner.invoke(app, ["sweep", str(spec_file), "--out", str(out)])
    assert res.exit_code == 0, res.output
    train = open_run(out / f"{CELL}.train")
    assert {e.kind for e in train.episodes} <= {"train", "test"}
    rules = {}
    for suffix in ("", "-point"):
        run = open_run(out / f"{CELL}.eval{suffix}")
        assert len(run.episodes) == 3
        rules[suffix] = run.manifest["sim_config"]["capture_rule"]
    assert rules == {"": "swept", "-point": "point"}
    res = runner.invoke(app, ["sweep", str(spec_file), "--out", str(out)])
    assert res.exit_code == 0 and "nothing to do" in res.output
