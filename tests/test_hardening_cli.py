"""Bad input and failures a user meets: one line on stderr, exit code 2, no traceback, and
nothing recorded lost; a failed start leaves nothing that blocks a retry; checkpoint paths
in every spelling; flags that clear once a resumed run is whole."""

from __future__ import annotations

import errno
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pepcrl_tools.cli.main import main
from recorders import open_run

TINY = ("--map", "tiny", "--scenario", "P2-E1")
TRAIN = (*TINY, "--algo", "pepcrl", "--epochs", "2", "--updates-per-epoch", "5",
         "--max-steps", "60", "--seed", "1")  # fmt: skip


def cli(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    """Run the console script in-process: (exit code, stdout, stderr)."""
    old = sys.argv
    sys.argv = ["pepcrl-tools", *map(str, args)]
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        sys.argv = old
    out = capsys.readouterr()
    return code, out.out, out.err


def one_line(result: tuple[int, str, str], *needles: str) -> str:
    code, out, err = result
    assert code == 2, (out, err)
    text = err.strip()
    assert "Traceback" not in out + err
    assert len(text.splitlines()) == 1, text
    for n in needles:
        assert n in text, text
    return text


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("trained") / "run"
    old = sys.argv
    sys.argv = ["pepcrl-tools", "record", *TRAIN, "--out", str(out)]
    try:
        with pytest.raises(SystemExit) as exc:
            main()
    finally:
        sys.argv = old
    assert exc.value.code == 0
    return out


# --- values --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, needle",
    [
        (("--seed", "-1"), "--seed"),
        (("--episodes", "0"), "--episodes"),
        (("--max-steps", "0"), "--max-steps"),
        (("--algo", "pepcrl", "--epochs", "0"), "--epochs"),
        (("--algo", "greedy", "--epochs", "5"), "greedy does not learn"),
        (("--workers", "1000"), "--workers 1000: expected 1 to"),
        (("--algo", "pepcrl", "--epochs", "1", "--set", "dqn.lr=-1"), "learning rate"),
        (("--algo", "pepcrl", "--epochs", "1", "--set", "dqn.lr=nan"), "finite"),
        (("--algo", "pepcrl", "--epochs", "1", "--set", "dqn.lr=inf"), "finite"),
        (("--algo", "pepcrl", "--epochs", "1", "--set", "pn.lr=0"), "learning rate"),
        (("--algo", "pepcrl", "--epochs", "1", "--set", "dqn.eps_end=2"), "[0, 1]"),
        (("--algo", "pepcrl", "--epochs", "1", "--set", "dqn.batch_size=-3"), ">= 0"),
    ],
)
def test_bad_values_are_one_line_and_create_nothing(capsys, tmp_path, args, needle) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "run"
    one_line(cli(capsys, "record", *TINY, *args, "--out", out), needle)
    assert not out.exists()


def test_out_that_cannot_be_made(capsys, tmp_path) -> None:  # type: ignore[no-untyped-def]
    one_line(cli(capsys, "record", *TINY, "--out", "/proc/nowhere/run"), "cannot create")
    (tmp_path / "file").write_text("x")
    one_line(cli(capsys, "record", *TINY, "--out", tmp_path / "file" / "run"), "Not a directory")


# --- failures while recording ----------------------------------------------------------
def test_full_disk_keeps_the_finished_episodes(capsys, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import recorders.writer as writer

    good = tmp_path / "good"
    assert cli(capsys, "record", *TINY, "--episodes", "6", "--out", good)[0] == 0
    budget = int((good / "part-00000.mcap").stat().st_size * 0.7)
    real = writer._GuardedFile.write
    written = {"n": 0}

    def write(self, data):  # type: ignore[no-untyped-def]
        if written["n"] + len(data) > budget:
            self._fh.write(data[: max(0, budget - written["n"])])  # a partial write, then
            written["n"] = budget
            raise self._fail(OSError(errno.ENOSPC, "No space left on device"))
        written["n"] += len(data)
        return real(self, data)

    monkeypatch.setattr(writer._GuardedFile, "write", write)
    out = tmp_path / "full"
    one_line(cli(capsys, "record", *TINY, "--episodes", "6", "--out", out),
             "No space left on device", "kept")  # fmt: skip
    monkeypatch.undo()
    run = open_run(out)
    ids = [e.episode_id for e in run.episodes]
    assert 2 <= len(ids) < 6 and ids == list(range(len(ids)))
    want = open_run(good)
    for ref in run.episodes:  # exactly the episodes of the good run
        assert run.load_episode(ref).pursuer_xy.tobytes() == (
            want.load_episode(ref.episode_id).pursuer_xy.tobytes()
        )


def test_a_failed_start_leaves_nothing_in_the_way(capsys, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import pepcrl_tools.runner as runner
    from pepcrl_tools.sim.config import ConfigError

    def boom(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise ConfigError("the first episode failed")

    monkeypatch.setattr(runner, "run_episode", boom)
    out = tmp_path / "run"
    one_line(cli(capsys, "record", *TINY, "--out", out), "the first episode failed")
    assert not out.exists()
    monkeypatch.undo()
    assert cli(capsys, "record", *TINY, "--out", out)[0] == 0  # the retry just works
    assert len(open_run(out).episodes) == 1


def test_two_resumes_at_once(capsys, trained, tmp_path) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from recorders.writer import lock_run; "
         "lock_run(sys.argv[1]); print('locked', flush=True); time.sleep(60)", str(run)],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        before = sorted(p.name for p in run.rglob("*"))
        one_line(cli(capsys, "record", *TRAIN, "--out", run, "--resume"),
                 "another pepcrl-tools process", str(holder.pid))  # fmt: skip
        assert sorted(p.name for p in run.rglob("*")) == before  # nothing moved
    finally:
        holder.kill()
        holder.wait()
    assert cli(capsys, "record", *TRAIN, "--out", run, "--resume")[0] == 0


# --- manifests -------------------------------------------------------------------------
@pytest.mark.parametrize("bad", ["[1, 2]", '"text"', '{"seed": "one", "n_pursuers": [2]}'])
def test_bad_manifests(capsys, trained, tmp_path, bad) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    (run / "manifest.json").write_text(bad)
    code, out, err = cli(capsys, "inspect", run)
    assert code == 0 and "manifest" in out and "Traceback" not in out + err
    assert cli(capsys, "report", run, "--kind", "test", "--format", "csv")[0] == 0
    one_line(cli(capsys, "record", *TRAIN, "--out", run, "--resume"), "manifest")
    # retrain needs no manifest (the log holds the episodes): it runs, or says why not
    code, out, err = cli(capsys, "retrain", run, "--out", tmp_path / "o", "--pn-epochs", "1")
    assert code in (0, 2) and "Traceback" not in out + err


# --- viewer ----------------------------------------------------------------------------
def test_view_spawn_without_a_viewer(capsys, trained, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    one_line(cli(capsys, "view", trained, "--spawn"), "--spawn", "--save")


# --- checkpoints -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "form", ["", "epoch-1", "epoch_1", "checkpoints/epoch_1", "checkpoints/epoch_00001"],
)  # fmt: skip
def test_checkpoint_paths_in_every_spelling(capsys, trained, tmp_path, form) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "eval"
    code, _out, err = cli(capsys, "record", *TINY, "--checkpoint", trained / form,
                          "--episodes", "1", "--out", out)  # fmt: skip
    assert code == 0, err
    assert json.loads((out / "manifest.json").read_text())["algo"] == "pepcrl"


def test_an_evaluation_reads_its_training_log_once(capsys, trained, tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    # checking a checkpoint against its run's hashes reads the whole training log (1.8 s
    # for a T3OMVP grid3x3 run): the policy factory and the manifest share one check
    import pepcrl_tools.recording.checkpoints as ck

    calls: list[Path] = []
    real = ck._check_complete

    def counted(folder: Path, run: Path) -> Path:
        calls.append(folder)
        return real(folder, run)

    monkeypatch.setattr(ck, "_check_complete", counted)
    out = tmp_path / "eval"
    code, _out, err = cli(capsys, "record", *TINY, "--checkpoint", trained / "epoch-1",
                          "--episodes", "1", "--out", out)  # fmt: skip
    assert code == 0, err
    assert [c.name for c in calls] == ["epoch_00001"]
    assert json.loads((out / "manifest.json").read_text())["checkpoint_epoch"] == 1


def test_a_missing_checkpoint_lists_the_existing_ones(capsys, trained, tmp_path) -> None:  # type: ignore[no-untyped-def]
    one_line(cli(capsys, "record", *TINY, "--checkpoint", trained / "epoch-7", "--out",
                 tmp_path / "e"), "epoch 7", "epoch-0, epoch-1")  # fmt: skip


def test_incomplete_checkpoints_are_refused(capsys, trained, tmp_path) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    # an epoch folder the log never recorded (the run died while writing it)
    shutil.copytree(run / "checkpoints" / "epoch_00001", run / "checkpoints" / "epoch_00002")
    one_line(cli(capsys, "record", *TINY, "--checkpoint", run, "--out", tmp_path / "a"),
             "not in the run's log")  # fmt: skip
    shutil.rmtree(run / "checkpoints" / "epoch_00002")
    # a file cut short
    ck = run / "checkpoints" / "epoch_00001" / "pursuer_0.ckpt"
    ck.write_bytes(ck.read_bytes()[:100])
    one_line(cli(capsys, "record", *TINY, "--checkpoint", run, "--out", tmp_path / "b"),
             "sha256")  # fmt: skip
    # a retrain killed midway (no retrain.json)
    manifest = json.loads((run / "manifest.json").read_text())
    (run / "manifest.json").write_text(json.dumps({**manifest, "kind": "retrain"}))
    one_line(cli(capsys, "record", *TINY, "--checkpoint", run / "epoch-0", "--out",
                 tmp_path / "c"), "retrain did not finish")  # fmt: skip


# --- resume ----------------------------------------------------------------------------
def test_resume_after_a_crash_between_epochs_leaves_no_flag(capsys, trained, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from recorders.reader import _footer

    run = tmp_path / "run"
    shutil.copytree(trained, run)
    last = run / "part-00001.mcap"
    data = last.read_bytes()
    foot = _footer(data)
    assert foot is not None
    cut = data[: foot[1] - 13]  # no data-end record, no summary, no footer: a crash
    last.write_bytes(cut)
    flagged = open_run(run).problems
    assert any("without a footer" in p for p in flagged)
    code, out, err = cli(capsys, "record", *TRAIN, "--out", run, "--resume")
    assert code == 0, err
    assert "closed part-00001.mcap" in out
    after = open_run(run)
    assert not after.problems, after.problems
    assert (run / "superseded" / "part-00001.mcap").read_bytes() == cut  # kept as it was
    ids = [e.episode_id for e in open_run(trained).episodes]
    assert [e.episode_id for e in after.episodes] == ids
    # the closed copy holds every message of the original, and third-party tools agree
    from mcap.reader import make_reader

    def messages(path: Path) -> list[tuple[str, int, bytes]]:
        with open(path, "rb") as fh:
            return [(c.topic, m.log_time, m.data) for _s, c, m in make_reader(fh).iter_messages()]

    assert messages(last) == messages(trained / "part-00001.mcap")
    rerun = Path(sys.executable).parent / "rerun"
    if rerun.exists():
        check = subprocess.run([str(rerun), "mcap", "check", str(last)], capture_output=True,
                               text=True, timeout=120)  # fmt: skip
        assert check.returncode == 0, check.stdout + check.stderr


def test_resume_always_makes_superseded(capsys, trained, tmp_path) -> None:  # type: ignore[no-untyped-def]
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    assert cli(capsys, "record", *TRAIN, "--out", run, "--resume")[0] == 0
    assert (run / "superseded").is_dir()


def test_retrain_json_is_strict_json(tmp_path) -> None:
    import numpy as np

    from pepcrl_tools.cli.retrain import _finite

    data = {"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": np.float32("nan")}, "e": 2}
    text = json.dumps(_finite(data), allow_nan=False)
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": {"d": None}, "e": 2}


# --- 80 columns ------------------------------------------------------------------------
def _fits(text: str) -> None:
    for line in text.splitlines():
        assert len(line) <= 80, line
        assert "…" not in line, line
    assert "..." not in text.split("Commands:")[-1] if "Commands:" in text else True


@pytest.mark.parametrize(
    "args", [[], ["record"], ["inspect"], ["retrain"], ["report"], ["view"], ["maps"],
             ["maps", "list"], ["bench"], ["bench", "record"]],
)  # fmt: skip
def test_help_fits_80_columns(monkeypatch, args) -> None:  # type: ignore[no-untyped-def]
    from typer.testing import CliRunner

    from pepcrl_tools.cli.main import app

    monkeypatch.setenv("COLUMNS", "80")
    res = CliRunner().invoke(app, [*args, "--help"], terminal_width=80)
    assert res.exit_code == 0, res.output
    _fits(res.output)
    if args == ["record"]:
        assert "--episodes-per-epoch" in res.output and "--updates-per-epoch" in res.output


def test_inspect_and_maps_list_fit_80_columns(capsys, trained, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.setenv("COLUMNS", "80")
    import maps

    code, out, _ = cli(capsys, "maps", "list")
    assert code == 0
    _fits(out)
    lines = out.splitlines()
    rule = next(i for i, ln in enumerate(lines) if ln.strip() and set(ln.strip()) == {"─"})
    body = []
    for ln in lines[rule + 1 :]:
        if not ln.strip():
            break
        body.append(ln.split()[0])
    assert body == list(maps.MAP_NAMES)  # one line per map, no wrapped cell
    code, out, _ = cli(capsys, "inspect", trained)
    assert code == 0
    table = out[out.index("files") : out.index("reward: ")]
    _fits(table)
    assert "part-00000.mcap" in table and "part-00001.mcap" in table  # the files, whole
    assert " 00001 " in table  # the episodes' file, by its part number


def test_readme_lists_every_verb_and_benchmark() -> None:
    import re

    import typer

    from pepcrl_tools.cli import bench
    from pepcrl_tools.cli.main import app

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split("## The command line", 1)[1].split("```")[1]
    listed = set(re.findall(r"^pepcrl-tools (\w+)", block, re.M))
    verbs = {c.name for c in app.registered_commands} | {
        g.name for g in app.registered_groups if isinstance(g.typer_instance, typer.Typer)
    }
    assert listed == verbs
    benches = re.search(r"^pepcrl-tools bench ([\w|]+)", block, re.M)
    assert benches is not None
    assert set(benches.group(1).split("|")) == {c.name for c in bench.app.registered_commands}
    # the evaluation example reports only runs that it records
    example = readme.split("## Training, evaluation, resuming", 1)[1].split("```")[1]
    made = set(re.findall(r"--out (\S+)", example))
    for line in example.splitlines():
        if line.startswith("pepcrl-tools report"):
            runs = [w for w in line.split()[2:] if w.startswith("runs/")]
            assert runs and set(runs) <= made, line


def test_progress_without_a_terminal_prints_lines_with_an_eta(capsys, tmp_path) -> None:  # type: ignore[no-untyped-def]
    code, out, _ = cli(capsys, "record", *TINY, "--episodes", "4", "--out", tmp_path / "r")
    assert code == 0
    lines = [ln for ln in out.splitlines() if ln.startswith("greedy tiny P2-E1: ")]
    assert lines[0].startswith("greedy tiny P2-E1: 1/4 SR") and "ETA" in lines[0]
    assert lines[-1].startswith("greedy tiny P2-E1: 4/4") and "ETA" not in lines[-1]


def test_line_progress_paces_itself() -> None:
    import io

    from rich.console import Console

    from pepcrl_tools.cli.common import LineProgress

    buf = io.StringIO()
    p = LineProgress(Console(file=buf, width=80), every_s=3600)
    with p:
        t = p.add_task("train", total=10, completed=2, status="")
        for k in range(3, 11):
            p.update(t, completed=k, status=f"r {k}")
    lines = buf.getvalue().splitlines()
    assert [ln.split(":")[1].split()[0] for ln in lines] == ["3/10", "10/10"]


@pytest.mark.parametrize("value", ["bogus", "sometimes"])
def test_a_bad_fastpath_switch_is_one_line(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path, value: str
) -> None:
    monkeypatch.setenv("PEPCRL_FASTPATH", value)
    res = cli(
        capsys, "record", *TINY, "--algo", "greedy", "--episodes", "1", "--out", tmp_path / "r"
    )
    one_line(res, "PEPCRL_FASTPATH", "auto, on or off", repr(value))
