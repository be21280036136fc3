"""One interrupt path: Ctrl-C (SIGINT to the whole process group, as a terminal sends it)
or SIGTERM stops `record --workers 2` within seconds, with exit code 130 / 143, no
traceback, no process left, and the finished episodes readable; a SIGKILLed parent
takes its workers with it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pepcrl_tools.cli.main import app
from recorders import open_run

EPISODES = 60


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie waiting to be reaped counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def _group(pgid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            out.append(int(d.name))
    return out


def _start(out: Path) -> subprocess.Popen:
    args = ["record", "--map", "tiny", "--scenario", "P2-E1", "--episodes", str(EPISODES),
            "--workers", "2", "--seed", "5", "--out", str(out)]  # fmt: skip
    return subprocess.Popen(
        [sys.executable, "-m", "pepcrl_tools.cli.main", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # its own process group, like a shell job
        text=True,
    )


def _wait_for_episodes(proc: subprocess.Popen, out: Path, episodes: int = 2) -> list[int]:
    """Wait until ``episodes`` are on disk and both workers run; return the workers."""
    from recorders import LogError, scan_file

    deadline = time.time() + 120
    while True:
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "no episode recorded within 120 s"
        part = out / "part-00000.mcap"
        workers = [p for p in _group(proc.pid) if p != proc.pid and _is_worker(p)]
        if part.exists() and len(workers) >= 2:
            try:
                if len(scan_file(part).episodes) >= episodes:
                    return workers
            except LogError:  # the header is still being written
                pass
        time.sleep(0.2)


def _is_worker(pid: int) -> bool:
    try:
        return b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def _finish(proc: subprocess.Popen, seconds: float = 10.0) -> tuple[str, str, float]:
    t0 = time.time()
    try:
        stdout, stderr = proc.communicate(timeout=seconds)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail(f"still running {seconds} s after the signal")
    return stdout, stderr, time.time() - t0


@pytest.mark.parametrize(
    "sig, code",
    [(signal.SIGINT, 130), pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow)],
)
def test_signal_to_the_group_stops_every_worker(tmp_path: Path, sig: int, code: int) -> None:
    out = tmp_path / "run"
    proc = _start(out)
    workers = _wait_for_episodes(proc, out)
    os.killpg(proc.pid, sig)
    _stdout, stderr, took = _finish(proc)
    assert proc.returncode == code, stderr
    assert took < 10
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert "interrupted" in stderr and "finished and kept" in stderr, stderr
    deadline = time.time() + 5
    while _group(proc.pid) and time.time() < deadline:
        time.sleep(0.1)
    assert not _group(proc.pid), "a process of the run outlived it"
    assert not any(_alive(w) for w in workers)
    # the finished episodes are there, in order, and the file was closed cleanly
    run = open_run(out)
    ids = [e.episode_id for e in run.episodes]
    assert 0 < len(ids) < EPISODES and ids == list(range(len(ids)))
    assert all(f.complete for f in run.files)
    assert not [p for p in run.problems if "partial" not in p], run.problems
    res = CliRunner().invoke(app, ["report", str(out), "--format", "csv"])
    assert res.exit_code == 0, res.output
    assert "greedy" in res.output


@pytest.mark.slow
def test_workers_die_with_a_sigkilled_parent(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = _start(out)
    workers = _wait_for_episodes(proc, out)
    proc.kill()  # SIGKILL to the parent alone
    proc.communicate()
    deadline = time.time() + 3
    while any(_alive(w) for w in workers) and time.time() < deadline:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers), "a worker outlived its killed parent by 3 s"
    run = open_run(out)  # what was finished is still read
    assert run.episodes and [e.episode_id for e in run.episodes] == list(range(len(run.episodes)))


def test_a_worker_error_reaches_the_parent_as_itself(tmp_path: Path) -> None:
    import functools

    from pepcrl_tools.agents.heuristics import make_heuristic
    from pepcrl_tools.runner import WorldSpec, run_parallel
    from pepcrl_tools.sim import Scenario, SimConfig
    from pepcrl_tools.sim.network import NetworkError

    bad = tmp_path / "broken.net.xml"
    bad.write_text("<net><edge id=")
    spec = WorldSpec(
        net_path=str(bad),
        scenario=Scenario.parse("P2-E1"),
        sim=SimConfig(),
        n_background=0,
        policy_factory=functools.partial(make_heuristic, "greedy"),
    )
    t0 = time.time()
    with pytest.raises(NetworkError):
        list(run_parallel(spec, [(0, 1), (1, 2), (2, 3)], 2))
    assert time.time() - t0 < 30


@pytest.mark.slow
def test_ctrl_c_in_training_then_resume_is_the_uninterrupted_run(tmp_path: Path) -> None:
    args = ["record", "--map", "tiny", "--scenario", "P3-E1", "--algo", "pepcrl", "--epochs",
            "4", "--seed", "4", "--max-steps", "150", "--updates-per-epoch", "20"]  # fmt: skip
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "pepcrl_tools.cli.main", *args, "--out",
                             str(out)], start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    deadline = time.time() + 180
    while not (out / "part-00002.mcap").exists():
        assert proc.poll() is None and time.time() < deadline
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _stdout, stderr, _took = _finish(proc, 30)
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr
    runner = CliRunner()
    res = runner.invoke(app, [*args, "--out", str(out), "--resume"])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, [*args, "--out", str(tmp_path / "fresh")])
    assert res.exit_code == 0, res.output
    a, b = open_run(out), open_run(tmp_path / "fresh")
    key = lambda r: [(e.episode_id, e.epoch, e.kind, e.seed, e.steps) for e in r.episodes]  # noqa: E731
    assert key(a) == key(b) and not a.problems
    sha = lambda r: {(c.epoch, c.agent): c.sha256 for c in r.checkpoints()}  # noqa: E731
    assert sha(a) == sha(b)
