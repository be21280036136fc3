"""The MCAP log: exact round trip, determinism, crash recovery, damage, rotation, frames."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

import recorders
from pepcrl_tools.sim.types import EpisodeSummary, StepFrame
from pepcrl_tools.testing.frames import summarize, synthetic_frames
from recorders import LogError, LogWriter, RunWriter, open_run

REPO = Path(__file__).resolve().parents[1]
NET = b'<net version="1.20"><location netOffset="0,0"/></net>\n'


def meta(episode_id: int, *, n: int = 6, m: int = 3, epoch: int = -1, kind: str = "train"):
    return {
        "run_id": "run-a",
        "episode_id": episode_id,
        "seed": 100 + episode_id,
        "map_name": "grid3x3",
        "map_sha256": recorders.map_sha256(NET),
        "scenario": f"P{n}-E{m}",
        "algo": "greedy",
        "kind": kind,
        "epoch": epoch,
        "sim_config": {"max_steps": 800, "detail": "full"},
    }


def episode(seed: int, *, steps: int = 30, n: int = 6, m: int = 3, bg: int | None = 20):
    frames = list(
        synthetic_frames(n_pursuers=n, n_evaders=m, n_lanes=12, steps=steps, n_background=bg,
                         seed=seed)
    )  # fmt: skip
    rng = np.random.default_rng(seed)
    extras = [
        {
            "q_values": rng.normal(size=(n, 3)).astype(np.float32),
            "attention": rng.random((n, m)).astype(np.float32),
            "feature": rng.normal(size=8).astype(np.float32),
        }
        if f.step > 0
        else {}
        for f in frames
    ]
    return frames, extras, summarize(frames, wall_time_s=1.5)


def write_episode(
    w, episode_id: int, seed: int | None = None, **kw
) -> tuple[list, list, EpisodeSummary]:
    frames, extras, summary = episode(episode_id if seed is None else seed, **kw)
    ep = w.begin_episode(meta(episode_id, n=kw.get("n", 6), m=kw.get("m", 3)))
    for f, x in zip(frames, extras, strict=True):
        ep.write_step(f, **x)
    ep.end(summary)
    return frames, extras, summary


def assert_frames_equal(written: StepFrame, read: StepFrame) -> None:
    for f in dataclasses.fields(StepFrame):
        a, b = getattr(written, f.name), getattr(read, f.name)
        if isinstance(a, np.ndarray):
            assert isinstance(b, np.ndarray), f.name
            assert a.dtype == b.dtype and a.shape == b.shape, (f.name, a.dtype, b.dtype)
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f.name
        else:
            assert a == b, (f.name, a, b)


def record_run(run_dir: Path, episodes: int = 3, **kw) -> list:
    out = []
    manifest = {"seed": 7, "run_id": "run-a"}
    with RunWriter(
        run_dir, manifest=manifest, net_xml=NET, fsync=False, wall_times=False, **kw
    ) as w:
        for k in range(episodes):
            out.append(write_episode(w, k))
            w.write_update(
                update=k,
                agent=k % 2,
                pn_scores=np.arange(5, dtype=np.float32),
                sampling_probs=np.full(5, 0.2, np.float32),
                chosen_ids=[4, 1],
                beta=0.1 * k,
                is_weights=[0.5, 1.0],
                dqn_loss=0.25,
                epsilon=0.05,
            )
    return out


# --- round trip ------------------------------------------------------------------------
def test_reading_back_gives_exactly_the_frames_written(tmp_path: Path) -> None:
    buf = io.BytesIO()
    w = LogWriter(buf, net_xml=NET, run_id="run-a")
    written = [write_episode(w, 0), write_episode(w, 1, bg=None)]
    w.close()
    path = tmp_path / "one.mcap"
    path.write_bytes(buf.getvalue())
    run = open_run(path)
    assert run.problems == []
    assert [e.episode_id for e in run.episodes] == [0, 1]
    assert run.network_xml() == NET
    for ref, (frames, extras, summary) in zip(run.episodes, written, strict=True):
        assert ref.steps == summary.steps and ref.success == summary.success
        assert ref.captures == tuple(summary.captures)
        assert np.array_equal(ref.reward_per_agent, summary.reward_per_agent)
        assert ref.frames == len(frames) and ref.wall_time_s == 1.5
        assert ref.sim_config == {"max_steps": 800, "detail": "full"}
        assert (ref.n_pursuers, ref.n_evaders, ref.scenario) == (6, 3, "P6-E3")
        data = run.load_episode(ref)
        assert data.n_frames == len(frames)
        for i, f in enumerate(frames):
            assert_frames_equal(f, data.frame(i))
        assert np.isnan(data.q_values[0]).all() and np.isnan(data.attention[0]).all()
        for i in range(1, len(frames)):
            assert np.array_equal(data.q_values[i], extras[i]["q_values"])
            assert np.array_equal(data.attention[i], extras[i]["attention"])
            assert np.array_equal(data.feature[i], extras[i]["feature"])
    assert run.load_episode(1).background_xy is None


def test_learner_topics_round_trip(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "r", manifest={}, net_xml=NET, fsync=False) as w:
        write_episode(w, 0, steps=3)
        w.write_update(update=3, agent=1, epoch=2, pn_scores=[0.5, 0.25, 0.125],
                       sampling_probs=[0.2, 0.3, 0.5], chosen_ids=[2, 0, 2**40], beta=0.4,
                       is_weights=[1.0, 0.5, 0.25], dqn_loss=1.25, epsilon=0.1)  # fmt: skip
        w.write_pn_update(update=3, epoch=2, delta_r=[1.0, -2.0, 0.5], pn_loss=0.75)
        w.write_checkpoint(epoch=2, agent=-1, sha256="ab" * 32, path="ckpt/epoch-2.pt")
    run = open_run(tmp_path / "r")
    (u,) = run.updates()
    assert (u.update, u.agent, u.epoch, u.beta, u.dqn_loss, u.epsilon) == (3, 1, 2, 0.4, 1.25, 0.1)
    assert u.pn_scores.tolist() == [0.5, 0.25, 0.125] and u.chosen_ids.tolist() == [2, 0, 2**40]
    assert u.sampling_probs.dtype == np.float32 and u.is_weights.tolist() == [1.0, 0.5, 0.25]
    (p,) = run.pn_updates()
    assert p.delta_r.tolist() == [1.0, -2.0, 0.5] and p.pn_loss == 0.75
    (c,) = run.checkpoints()
    assert (c.epoch, c.agent, c.sha256, c.path) == (2, -1, "ab" * 32, "ckpt/epoch-2.pt")


def test_third_party_mcap_reader_decodes_every_message(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    record_run(tmp_path / "r", episodes=2)
    with open(tmp_path / "r" / "part-00000.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        topics = [ch.topic for _s, ch, _m, _p in reader.iter_decoded_messages()]
        fh.seek(0)
        attachments = list(make_reader(fh).iter_attachments())
    assert topics.count("/episode/step") == 62 and topics.count("/learner/update") == 2
    assert [a.name for a in attachments] == ["net.xml"] and attachments[0].data == NET


# --- determinism -----------------------------------------------------------------------
def test_same_inputs_give_identical_bytes(tmp_path: Path) -> None:
    record_run(tmp_path / "a")
    record_run(tmp_path / "b")
    for name in ("part-00000.mcap", "manifest.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    # and a different input changes them
    with RunWriter(tmp_path / "c", manifest={"seed": 7}, net_xml=NET, fsync=False,
                   wall_times=False) as w:  # fmt: skip
        write_episode(w, 0, seed=99)
    assert (tmp_path / "c" / "part-00000.mcap").read_bytes() != (
        tmp_path / "a" / "part-00000.mcap"
    ).read_bytes()


def test_wall_times_are_kept_unless_disabled(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "w", manifest={}, net_xml=NET, fsync=False) as w:
        write_episode(w, 0, steps=2)
    assert open_run(tmp_path / "w").episodes[0].wall_time_s == 1.5
    record_run(tmp_path / "z", episodes=1)
    assert open_run(tmp_path / "z").episodes[0].wall_time_s == 0.0


# --- crash safety ----------------------------------------------------------------------
def _cut_points(path: Path) -> tuple[int, int]:
    """Byte offsets of the end of episode 1's summary chunk and the middle of episode 2."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    # per episode: a meta chunk, then the steps+summary chunk (plus a learner chunk)
    ends = [c.chunk_start_offset + c.chunk_length for c in chunks]
    return ends, chunks


@pytest.mark.parametrize("keep_episodes", [0, 1, 2])
def test_truncated_copy_keeps_every_finished_episode(tmp_path: Path, keep_episodes: int) -> None:
    from mcap.reader import make_reader

    record_run(tmp_path / "r", episodes=3)
    src = tmp_path / "r" / "part-00000.mcap"
    data = src.read_bytes()
    with open(src, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    # the chunk holding episode k's summary ends its episode; cut in the middle of the
    # chunk after the next meta chunk (i.e. inside episode keep_episodes' frames)
    step_chunks = [c for c in chunks if c.message_end_time > c.message_start_time]
    target = step_chunks[keep_episodes]
    cut = target.chunk_start_offset + target.chunk_length // 2
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(data[:cut])
    run = open_run(bad)
    assert [e.episode_id for e in run.episodes] == list(range(keep_episodes))
    partial = [p for p in run.problems if f"partial episode {keep_episodes} " in p]
    assert len(partial) == 1 and "cut.mcap" in partial[0], run.problems
    assert any("truncated" in p for p in run.problems)
    for ref in run.episodes:  # frames of recovered episodes still load
        assert run.load_episode(ref).n_frames == 31


def test_every_prefix_reads_without_error(tmp_path: Path) -> None:
    record_run(tmp_path / "r", episodes=2)
    data = (tmp_path / "r" / "part-00000.mcap").read_bytes()
    counts = []
    for cut in range(0, len(data), max(1, len(data) // 97)):
        p = tmp_path / "p.mcap"
        p.write_bytes(data[:cut])
        try:
            counts.append(len(open_run(p).episodes))
        except LogError as exc:  # a prefix shorter than the file header is unreadable
            assert "p.mcap" in str(exc) and "\n" not in str(exc)
            assert cut < 2048
            counts.append(0)
    assert counts == sorted(counts) and counts[-1] == 2


_CHILD = """
import sys, time
import numpy as np
sys.path.insert(0, {tests!r})
from test_recorders import write_episode, meta, episode, NET
from recorders import RunWriter
with RunWriter({out!r}, manifest={{"seed": 1}}, net_xml=NET) as w:
    write_episode(w, 0)
    write_episode(w, 1)
    frames, extras, _ = episode(2)
    ep = w.begin_episode(meta(2))
    for f in frames[:10]:
        ep.write_step(f)
    print("ready", flush=True)
    time.sleep(60)
"""


def _child(out: Path) -> subprocess.Popen:
    code = _CHILD.format(tests=str(REPO / "tests"), out=str(out))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, cwd=REPO, env=env,
                            text=True)  # fmt: skip
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc


def test_sigkill_loses_only_the_episode_in_progress(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pepcrl_tools.cli.main import app

    proc = _child(tmp_path / "run")
    proc.kill()  # SIGKILL
    proc.wait(timeout=10)
    run = open_run(tmp_path / "run")
    assert [e.episode_id for e in run.episodes] == [0, 1]
    assert any("partial episode 2 " in p for p in run.problems), run.problems
    assert run.manifest["seed"] == 1
    result = CliRunner().invoke(app, ["inspect", str(tmp_path / "run"), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert [e["episode_id"] for e in info["episodes"]] == [0, 1]
    assert any("partial episode 2 " in p for p in info["problems"])
    assert info["files"][0]["complete"] is False


def test_sigint_closes_the_file_cleanly(tmp_path: Path) -> None:
    proc = _child(tmp_path / "run")
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=10)
    run = open_run(tmp_path / "run")
    assert [e.episode_id for e in run.episodes] == [0, 1]
    assert run.files[0].complete  # footer written
    (problem,) = run.problems
    assert "partial episode 2 " in problem and "KeyboardInterrupt" in problem


def test_exception_inside_the_writer_marks_the_episode_partial(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), RunWriter(tmp_path / "r", manifest={}, net_xml=NET,
                                                fsync=False) as w:  # fmt: skip
        write_episode(w, 0, steps=3)
        ep = w.begin_episode(meta(1))
        ep.write_step(episode(1, steps=3)[0][0])
        raise RuntimeError("boom")
    run = open_run(tmp_path / "r")
    assert [e.episode_id for e in run.episodes] == [0]
    assert run.files[0].complete and "interrupted: RuntimeError" in run.problems[0]


# --- damage ----------------------------------------------------------------------------
def _one_line(exc: pytest.ExceptionInfo, name: str) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and name in msg, msg
    return msg


def test_corrupt_chunk_costs_only_its_episode(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    written = record_run(tmp_path / "r", episodes=2)
    src = tmp_path / "r" / "part-00000.mcap"
    with open(src, "rb") as fh:
        chunk = make_reader(fh).get_summary().chunk_indexes[1]  # episode 0's frames
    data = bytearray(src.read_bytes())
    at = chunk.chunk_start_offset + chunk.chunk_length - 40
    data[at] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    run = open_run(bad)
    assert [e.episode_id for e in run.episodes] == [1]
    (d,) = run.files[0].damaged
    assert d.start == chunk.chunk_start_offset and d.episodes == [0]
    assert d.end > at
    line = next(p for p in run.problems if "damaged" in p)
    assert f"bytes {d.start}-{d.end}" in line and "episodes 0 dropped" in line
    frames, _extras, _summary = written[1]
    data1 = run.load_episode(run.episodes[0])
    assert data1.n_frames == len(frames)
    for t, f in enumerate(frames):
        assert_frames_equal(f, data1.frame(t))


def test_not_mcap_is_a_one_line_error(tmp_path: Path) -> None:
    p = tmp_path / "notes.mcap"
    p.write_text("hello, not a log\n")
    with pytest.raises(LogError) as exc:
        open_run(p)
    assert "not an MCAP file" in _one_line(exc, "notes.mcap")


def test_foreign_mcap_is_a_one_line_error(tmp_path: Path) -> None:
    from mcap.writer import Writer

    p = tmp_path / "other.mcap"
    with open(p, "wb") as fh:
        w = Writer(fh)
        w.start()
        w.finish()
    with pytest.raises(LogError) as exc:
        open_run(p)
    assert "not a pepcrl log" in _one_line(exc, "other.mcap")


def test_newer_schema_major_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import recorders.writer as writer

    monkeypatch.setattr(writer, "SCHEMA_VERSION", "2.0")
    record_run(tmp_path / "r", episodes=1)
    with pytest.raises(LogError) as exc:
        open_run(tmp_path / "r" / "part-00000.mcap")
    assert "2.0" in _one_line(exc, "part-00000.mcap") and "newer" in str(exc.value)
    with pytest.raises(LogError):  # the manifest says so too
        open_run(tmp_path / "r")
    monkeypatch.setattr(writer, "SCHEMA_VERSION", "1.7")  # a newer minor is fine
    record_run(tmp_path / "minor", episodes=1)
    assert len(open_run(tmp_path / "minor").episodes) == 1


def test_run_with_one_bad_file_still_yields_its_good_episodes(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "r", manifest={}, net_xml=NET, fsync=False, rotate_bytes=1) as w:
        for k in range(6):  # one episode per file
            write_episode(w, k, steps=5)
    files = sorted((tmp_path / "r").glob("*.mcap"))
    assert len(files) == 6
    files[2].write_bytes(b"\x00" * 100)
    run = open_run(tmp_path / "r")
    assert [e.episode_id for e in run.episodes] == [0, 1, 3, 4, 5]
    assert len(run.problems) == 1 and "part-00002.mcap" in run.problems[0]
    frame = recorders.steps_frame(tmp_path / "r").collect()
    assert sorted(frame["episode_id"].unique().to_list()) == [0, 1, 3, 4, 5]


def test_writer_refuses_to_overwrite_a_run(tmp_path: Path) -> None:
    record_run(tmp_path / "r", episodes=1)
    before = (tmp_path / "r" / "part-00000.mcap").read_bytes()
    with pytest.raises(LogError) as exc:
        RunWriter(tmp_path / "r", manifest={}, net_xml=NET)
    _one_line(exc, str(tmp_path / "r"))
    assert (tmp_path / "r" / "part-00000.mcap").read_bytes() == before


def test_frames_that_do_not_match_the_meta_are_refused() -> None:
    w = LogWriter(io.BytesIO(), net_xml=NET)
    ep = w.begin_episode(meta(0, n=4, m=3))
    with pytest.raises(LogError, match="6 pursuers"):
        ep.write_step(episode(0)[0][0])


# --- rotation --------------------------------------------------------------------------
def test_rotation_by_size_at_episode_boundaries(tmp_path: Path) -> None:
    written = record_run(tmp_path / "r", episodes=5, rotate_bytes=20_000)
    run = open_run(tmp_path / "r")
    assert len(run.files) > 1 and run.problems == []
    assert [e.episode_id for e in run.episodes] == list(range(5))
    for f in run.files:  # every file stands alone: its own net.xml, readable by itself
        assert f.has_net and f.complete and f.schema_version == recorders.SCHEMA_VERSION
        assert open_run(f.path).network_xml() == NET
    clocks = [(e.clock_start, e.clock_end) for e in run.episodes]
    assert all(a[1] < b[0] for a, b in zip(clocks, clocks[1:], strict=False))
    assert len(list(run.updates())) == 5
    for ref, (frames, _x, _s) in zip(run.episodes, written, strict=True):
        assert_frames_equal(frames[-1], run.load_episode(ref).frame(len(frames) - 1))


def test_learner_records_rotate_between_episodes_and_keep_counting(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "r", manifest={}, net_xml=NET, fsync=False, rotate_bytes=1) as w:
        write_episode(w, 0, steps=2)
        for _ in range(3):
            w.write_pn_update(delta_r=np.ones(6), pn_loss=0.5)
            w.write_update(agent=0, pn_scores=[1.0], sampling_probs=[1.0], chosen_ids=[0],
                           beta=1.0, is_weights=[1.0], dqn_loss=0.0, epsilon=0.0)  # fmt: skip
    run = open_run(tmp_path / "r")
    assert len(run.files) == 7 and run.problems == []
    assert [u.update for u in run.updates()] == [0, 1, 2]
    assert [p.update for p in run.pn_updates()] == [0, 1, 2]


def test_rotation_per_epoch(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "r", manifest={}, net_xml=NET, fsync=False,
                   rotate_on_epoch=True) as w:  # fmt: skip
        for k, epoch in enumerate([0, 0, 1, 1, 1, 2]):
            frames, extras, summary = episode(k, steps=3)
            ep = w.begin_episode(meta(k, epoch=epoch))
            for f in frames:
                ep.write_step(f)
            ep.end(summary)
    run = open_run(tmp_path / "r")
    assert [len(f.episodes) for f in run.files] == [2, 3, 1]
    assert [{e.epoch for e in f.episodes} for f in run.files] == [{0}, {1}, {2}]


# --- Polars frames ---------------------------------------------------------------------
def test_episodes_and_steps_frames(tmp_path: Path) -> None:
    written = record_run(tmp_path / "a", episodes=2)
    record_run(tmp_path / "b", episodes=1)
    eps = recorders.episodes_frame([tmp_path / "a", tmp_path / "b"]).collect()
    assert eps.height == 3 and eps["run_id"].to_list() == ["run-a"] * 3
    frames, _x, summary = written[1]
    row = eps.row(1, named=True)
    expected = float(np.sum([f.pursuer_reward for f in frames], dtype=np.float64)) / (30 * 6)
    assert row["episode_id"] == 1 and row["steps"] == 30 and row["algo"] == "greedy"
    assert row["reward_mean"] == pytest.approx(expected, rel=1e-6)
    assert row["teleports"] == summary.teleports and row["scenario"] == "P6-E3"
    steps = recorders.steps_frame(tmp_path / "a").collect()
    assert steps.height == 2 * 31 * 6
    ep1 = steps.filter(pl.col("episode_id") == 1).sort("step", "agent")
    assert (
        ep1["reward"].to_numpy().tolist()
        == np.concatenate([f.pursuer_reward for f in frames]).tolist()
    )
    assert (
        ep1["x"].to_numpy().tolist()
        == np.concatenate([f.pursuer_xy[:, 0] for f in frames]).tolist()
    )
    assert ep1["action"].dtype == pl.Int8 and ep1["lane"].dtype == pl.Int32
    assert recorders.steps_frame([]).collect().height == 0


def test_repeated_episode_ids_in_one_file_are_told_apart(tmp_path: Path) -> None:
    with RunWriter(tmp_path / "r", manifest={}, net_xml=NET, fsync=False) as w:
        a = write_episode(w, 0, seed=1, steps=4)
        b = write_episode(w, 0, seed=2, steps=6)  # e.g. eval episode 0 of the next epoch
    run = open_run(tmp_path / "r")
    assert [e.steps for e in run.episodes] == [4, 6]
    for ref, (frames, _x, _s) in zip(run.episodes, [a, b], strict=True):
        data = run.load_episode(ref)
        assert data.n_frames == len(frames)
        assert_frames_equal(frames[-1], data.frame(len(frames) - 1))
    assert recorders.steps_frame(tmp_path / "r").collect().height == (5 + 7) * 6


@pytest.mark.parametrize(
    "episode_id,step,count", [(0, 0, 0), (3, 0, 1), (0, 7, 240), (2**20, 901, 5)]
)
def test_direct_background_encoding_matches_protobuf(
    episode_id: int, step: int, count: int
) -> None:
    from recorders.schema import MESSAGES, encode_background

    xy = np.random.default_rng(count).normal(0, 1e3, (count, 2)).astype(np.float32)
    xy[:1] = np.nan if count else xy[:1]
    ours = encode_background(episode_id, step, xy)
    theirs = MESSAGES["Background"](
        episode_id=episode_id, step=step, x=xy[:, 0].tolist(), y=xy[:, 1].tolist()
    ).SerializeToString()
    assert ours == theirs


def _with_mid_episode_updates(out: io.BytesIO, batch: int) -> None:
    w = LogWriter(out, net_xml=NET, run_id="run-a", wall_times=False, batch_frames=batch)
    frames, extras, summary = episode(4, steps=40)
    ep = w.begin_episode(meta(0))
    for f, x in zip(frames, extras, strict=True):
        ep.write_step(f, **x)
        if f.step % 9 == 0:
            w.write_pn_update(delta_r=np.full(6, f.step, np.float32), pn_loss=float(f.step))
    ep.end(summary)
    w.close()


def test_batching_changes_no_byte_and_keeps_log_time_order(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    outs = []
    for batch in (1, 7, 64, 256):
        buf = io.BytesIO()
        _with_mid_episode_updates(buf, batch)
        outs.append(buf.getvalue())
    assert outs[0] == outs[1] == outs[2] == outs[3]
    times = [m.log_time for _s, _c, m in make_reader(io.BytesIO(outs[0])).iter_messages(
        log_time_order=False)]  # fmt: skip
    assert times == sorted(times)
    path = tmp_path / "u.mcap"
    path.write_bytes(outs[0])
    pn = list(open_run(path).pn_updates())
    assert [p.clock for p in pn] == [0, 9, 18, 27, 36] and pn[2].pn_loss == 18.0


def test_learner_update_over_a_large_buffer(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    scores = rng.random(200_000, dtype=np.float32)
    probs = scores / scores.sum()
    with RunWriter(tmp_path / "r", manifest={}, net_xml=NET, fsync=False) as w:
        w.write_update(agent=5, pn_scores=scores, sampling_probs=probs, chosen_ids=[7, 199_999],
                       beta=0.01, is_weights=[], dqn_loss=2.0, epsilon=0.0)  # fmt: skip
    (u,) = open_run(tmp_path / "r").updates()
    assert np.array_equal(u.pn_scores, scores) and np.array_equal(u.sampling_probs, probs)
    assert u.is_weights.size == 0 and u.chosen_ids.tolist() == [7, 199_999] and u.agent == 5


def test_reopen_adds_files_and_continues_clock_and_numbers(tmp_path: Path) -> None:
    run_dir = tmp_path / "r"
    record_run(run_dir, episodes=2)
    manifest = (run_dir / "manifest.json").read_bytes()
    first = (run_dir / "part-00000.mcap").read_bytes()
    with RunWriter.reopen(run_dir, net_xml=NET, fsync=False) as w:
        write_episode(w, 2, steps=4)
        w.write_update(agent=0, pn_scores=[1.0], sampling_probs=[1.0], chosen_ids=[0], beta=1.0,
                       is_weights=[1.0], dqn_loss=0.0, epsilon=0.0)  # fmt: skip
    assert (run_dir / "manifest.json").read_bytes() == manifest
    assert (run_dir / "part-00000.mcap").read_bytes() == first
    run = open_run(run_dir)
    assert [f.path.name for f in run.files] == ["part-00000.mcap", "part-00001.mcap"]
    assert [e.episode_id for e in run.episodes] == [0, 1, 2] and run.problems == []
    clocks = [(e.clock_start, e.clock_end) for e in run.episodes]
    assert all(a[1] < b[0] for a, b in zip(clocks, clocks[1:], strict=False))
    assert [u.update for u in run.updates()] == [0, 1, 2]
    with pytest.raises(LogError):
        RunWriter.reopen(tmp_path / "nothing-here")


def test_reopen_after_a_crash_keeps_the_cut_file(tmp_path: Path) -> None:
    proc = _child(tmp_path / "run")
    proc.kill()
    proc.wait(timeout=10)
    cut = (tmp_path / "run" / "part-00000.mcap").read_bytes()
    with RunWriter.reopen(tmp_path / "run", net_xml=NET, fsync=False) as w:
        write_episode(w, 2, steps=3)
    assert (tmp_path / "run" / "part-00000.mcap").read_bytes() == cut
    run = open_run(tmp_path / "run")
    assert [e.episode_id for e in run.episodes] == [0, 1, 2]
    assert any("partial episode 2 " in p and "part-00000" in p for p in run.problems)


def test_schema_1_2_baseline_fields_round_trip_and_default_when_absent(tmp_path: Path) -> None:
    frames, _, summary = episode(3, steps=4, n=3, m=2)
    probs = np.array([[0.5, 0.25, 0.25], [0.0, 1.0, 0.0], [0.2, 0.3, 0.5]], np.float32)
    with RunWriter(tmp_path / "r", manifest={}, net_xml=NET, fsync=False) as w:
        ep = w.begin_episode(meta(0, n=3, m=2))
        for f in frames:
            if f.step == 2:  # only this frame carries a baseline's outputs
                ep.write_step(f, action_probs=probs, values=np.array([1.5, -2.0, 0.25]))
            else:
                ep.write_step(f, q_values=np.zeros((3, 3), np.float32))
        ep.end(summary)
        w.write_update(agent=0, epoch=1, pn_scores=[], sampling_probs=[], chosen_ids=[],
                       beta=0.0, is_weights=[], dqn_loss=0.5, epsilon=0.0, actor_loss=-1.25,
                       entropy=1.0, losses={"clip_fraction": 0.125, "approx_kl": 0.5})  # fmt: skip
        w.write_update(agent=1, epoch=1, pn_scores=[], sampling_probs=[], chosen_ids=[],
                       beta=0.0, is_weights=[], dqn_loss=0.5, epsilon=0.0)  # fmt: skip
        with pytest.raises(LogError):
            w.begin_episode(meta(1, n=3, m=2)).write_step(frames[0], values=np.zeros(2))
    run = open_run(tmp_path / "r")
    assert run.schema_version == "1.2"
    data = run.load_episode(run.episodes[0])
    assert data.action_probs is not None and data.values is not None
    np.testing.assert_array_equal(data.action_probs[2], probs)
    assert data.values[2].tolist() == [1.5, -2.0, 0.25]
    assert np.isnan(data.action_probs[1]).all() and np.isnan(data.values[0]).all()
    with_figures, without = run.updates()
    assert (with_figures.actor_loss, with_figures.entropy) == (-1.25, 1.0)
    assert with_figures.losses == {"clip_fraction": 0.125, "approx_kl": 0.5}
    # a record (or a file from before 1.2) without them reads the defaults
    assert (without.actor_loss, without.entropy, without.losses) == (0.0, 0.0, {})
    assert open_run(tmp_path / "r").load_episode(run.episodes[0]).q_values is not None
