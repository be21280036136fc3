"""The writer's thread: chunks that fill mid-episode, and the fsync after an episode's
end, run beside the stepping thread without changing a byte or a guarantee.

A chunk that fills inside an episode is compressed and written on the MCAP writer's one
worker thread, in chunk order; everything that writes the stream itself, ``tell`` and an
episode's end wait for it first. So the file is the same as written on one thread, an
ended episode is in the file when ``end`` returns (a killed process keeps it), an error
writing a chunk on the thread is raised on the stepping thread by the episode's end at
the latest, and ``flush``/``close`` return only after the fsync an end left running.
"""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from madeup_log import NET, meta

import recorders.mcap_writer as mw
from pepcrl_tools.testing.frames import summarize, synthetic_frames
from recorders import LogWriter, open_run


def _meta(episode_id: int) -> dict[str, object]:
    return meta(episode_id, run_id="thread")


def _frames(seed: int, steps: int = 120) -> list:
    return list(
        synthetic_frames(n_pursuers=4, n_evaders=2, n_lanes=30, steps=steps, n_background=60,
                         seed=seed)
    )  # fmt: skip


def _episodes(w: LogWriter, seeds: list[int]) -> None:
    for k, seed in enumerate(seeds):
        frames = _frames(seed)
        ep = w.begin_episode(_meta(k))
        for f in frames:
            ep.write_step(f, q_values=np.full((4, 3), f.step, np.float32))
        ep.end(summarize(frames))


def test_chunks_written_on_the_writers_thread_give_the_same_bytes(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    threads: list[str] = []
    real = mw.McapWriter._write_chunk

    def spy(self: mw.McapWriter, *args: object) -> None:
        threads.append(threading.current_thread().name)
        real(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(mw.McapWriter, "_write_chunk", spy)
    outs = []
    for background in (True, False):
        buf = io.BytesIO()
        w = LogWriter(buf, net_xml=NET, run_id="t", wall_times=False, chunk_size=8192,
                      background=background)  # fmt: skip
        _episodes(w, [1, 2, 3])
        w.close()
        outs.append(buf.getvalue())
    assert outs[0] == outs[1]
    assert any(t.startswith("mcap-chunks") for t in threads)  # (the first writer's)
    assert threading.main_thread().name in threads  # (the ends', and all of the second's)


class _FailingStream(io.BytesIO):
    """A stream that fails (disk full) once it holds ``budget`` bytes."""

    def __init__(self, budget: int) -> None:
        super().__init__()
        self.budget = budget

    def write(self, data: object) -> int:
        if self.tell() + len(data) > self.budget:  # type: ignore[arg-type]
            raise OSError(28, "No space left on device")
        return super().write(data)  # type: ignore[arg-type]


def test_a_chunk_that_fails_on_the_thread_fails_the_episode_by_its_end(tmp_path: Path) -> None:
    good = io.BytesIO()
    w = LogWriter(good, net_xml=NET, run_id="t", wall_times=False, chunk_size=8192)
    _episodes(w, [1])
    w.close()
    one_episode = len(good.getvalue())
    stream = _FailingStream(one_episode + 20_000)  # fails inside the second episode
    w = LogWriter(stream, net_xml=NET, run_id="t", wall_times=False, chunk_size=8192)
    _episodes(w, [1])
    frames = _frames(2)
    ep = w.begin_episode(_meta(1))
    with pytest.raises(OSError, match="No space left"):
        for f in frames:
            ep.write_step(f)
        ep.end(summarize(frames))
    assert len(stream.getvalue()) <= stream.budget
    path = tmp_path / "cut.mcap"
    path.write_bytes(stream.getvalue())
    assert [e.episode_id for e in open_run(path).episodes] == [0]  # the first one is kept


class _SyncedFile(io.BytesIO):
    def fileno(self) -> int:
        return 12345  # (never synced for real: fsync is replaced below)


def test_the_fsync_after_an_episode_runs_beside_and_flush_waits_for_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    done: list[tuple[str, float]] = []

    def slow_fsync(fd: int) -> None:
        time.sleep(0.2)
        done.append((threading.current_thread().name, time.monotonic()))

    monkeypatch.setattr(mw, "fsync", slow_fsync)
    w = LogWriter(_SyncedFile(), net_xml=NET, run_id="t", wall_times=False, fsync=True)
    frames = _frames(3, steps=10)
    ep = w.begin_episode(_meta(0))
    for f in frames:
        ep.write_step(f)
    t0 = time.monotonic()
    ep.end(summarize(frames))
    assert time.monotonic() - t0 < 0.15 and not done  # end() did not wait for the fsync
    w._mcap.wait_synced()
    assert len(done) == 1 and done[0][0].startswith("mcap-chunks")
    ep = w.begin_episode(_meta(1))
    ep.end(summarize(frames[:1]))
    w.flush()  # waits for the end's fsync, then syncs itself
    assert len(done) == 2
    w.close()


def test_a_chunk_still_being_written_is_waited_for_again_after_an_interrupt() -> None:
    """Ctrl-C while waiting for the writer's thread must not let the stepping thread write
    the file while a chunk is still being written there: the chunk stays in the list."""
    from concurrent.futures import Future

    class Interrupted(Future[None]):
        calls = 0

        def result(self, timeout: float | None = None) -> None:
            self.calls += 1
            if self.calls == 1:
                raise KeyboardInterrupt
            return super().result(timeout)

    writing = Interrupted()
    futures: list[Future[None]] = [writing]
    with pytest.raises(KeyboardInterrupt):
        mw._settle(futures)
    assert futures == [writing]
    writing.set_result(None)
    mw._settle(futures)
    assert futures == []
    failed, later = Future[None](), Future[None]()
    failed.set_exception(OSError("No space left on device"))
    later.set_result(None)
    futures = [failed, later]
    with pytest.raises(OSError):
        mw._settle(futures)
    assert futures == [later]  # (raised once; the next chunk is still waited for)
