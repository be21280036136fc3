"""The compiled step codec writes the log the Python writer writes, byte for byte.

``recorders.stepcodec`` turns each frame into MCAP message records in C++. Every test
here writes the same episodes twice, with ``PEPCRL_FASTPATH=on`` and ``off``, and
compares the whole files: the Step, Background and policy messages, their sequence
numbers and log times, the chunks (a small chunk size closes them between a frame's
messages), the message indexes, statistics and summary. The frames are the made-up ones
of ``test_step_batch`` (every edge value of the encoder), frames with float64 and int64
arrays, non-contiguous ones, and an episode where some frames hold an array the codec
does not read (float16: Python writes from there to the next drain).
"""

from __future__ import annotations

import dataclasses
import io
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_step_batch import _frame

import recorders
from pepcrl_tools.native import FastPathError
from pepcrl_tools.sim.types import StepFrame
from pepcrl_tools.testing.frames import summarize
from recorders import LogWriter, open_run, stepcodec
from recorders.schema import MESSAGES

NET = b'<net version="1.20"><location netOffset="0,0"/></net>\n'


def _compiled() -> Any:
    """The compiled codec, whatever PEPCRL_FASTPATH says (skips where it cannot be had)."""
    lib, why = stepcodec._load()
    if lib is None:
        pytest.skip(f"the step codec cannot be built here: {why}")
    return lib


@contextmanager
def _switch(value: str) -> Iterator[None]:
    before = os.environ.get("PEPCRL_FASTPATH")
    os.environ["PEPCRL_FASTPATH"] = value
    try:
        yield
    finally:
        if before is None:
            del os.environ["PEPCRL_FASTPATH"]
        else:
            os.environ["PEPCRL_FASTPATH"] = before


def _meta(episode_id: int, n: int, m: int) -> dict[str, object]:
    return {
        "run_id": "codec", "episode_id": episode_id, "seed": episode_id,
        "map_name": "made-up", "map_sha256": recorders.map_sha256(NET),
        "scenario": f"P{n}-E{m}", "algo": "greedy", "kind": "eval",
        "sim_config": {"max_steps": 800, "detail": "full"},
    }  # fmt: skip


def _log(episodes: list[tuple[int, list[StepFrame], list[dict]]], chunk: int, batch: int) -> bytes:
    buf = io.BytesIO()
    w = LogWriter(buf, net_xml=NET, run_id="codec", wall_times=False, chunk_size=chunk,
                  batch_frames=batch)  # fmt: skip
    for episode_id, frames, extras in episodes:
        n, m = frames[0].pursuer_lane.shape[0], frames[0].evader_lane.shape[0]
        ep = w.begin_episode(_meta(episode_id, n, m))
        for f, x in zip(frames, extras, strict=True):
            ep.write_step(f, **x)
        ep.end(summarize(frames))
    w.close()
    return buf.getvalue()


class _Counted:
    """The compiled codec, counting the frames it wrote whole."""

    def __init__(self, lib: object) -> None:
        self.lib, self.messages = lib, 0

    def append(self, *args: object) -> object:
        got = self.lib.append(*args)  # type: ignore[attr-defined]
        self.messages += got[1] == 3
        return got


def _both(episodes: list[tuple[int, list[StepFrame], list[dict]]], chunk: int, batch: int) -> bytes:
    """The log written by the compiled codec; asserts that it wrote messages and that
    Python writes the same bytes."""
    counted = _Counted(_compiled())
    real = stepcodec.library
    stepcodec.library = lambda: counted  # type: ignore[assignment]
    try:
        with _switch("on"):
            ours = _log(episodes, chunk, batch)
    finally:
        stepcodec.library = real  # type: ignore[assignment]
    assert counted.messages > 0
    with _switch("off"):
        theirs = _log(episodes, chunk, batch)
    assert ours == theirs
    return ours


def _extras(rng: np.random.Generator, frames: list[StepFrame], share: float) -> list[dict]:
    out = []
    for f in frames:
        n, m = f.pursuer_lane.shape[0], f.evader_lane.shape[0]
        x: dict[str, np.ndarray] = {}
        if f.step and rng.random() < share:
            x = {"q_values": rng.normal(size=(n, 3)), "attention": rng.random((n, m))}
            if rng.random() < 0.5:
                x["action_probs"] = rng.random((n, 3))
                x["values"] = rng.normal(size=n)
        out.append(x)
    return out


def _with_background(rng: np.random.Generator, f: StepFrame, b: int) -> StepFrame:
    xy = rng.uniform(-50, 4000, (b, 2)).astype(np.float32)
    if b:
        xy[0, 1] = np.nan
    return dataclasses.replace(f, background_xy=xy)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 7),
    k=st.integers(1, 90),
    big=st.booleans(),
    background=st.sampled_from([None, 0, 3, 240]),
    policy=st.sampled_from([0.0, 0.5, 1.0]),
    chunk=st.sampled_from([300, 4000, 1 << 20]),
    batch=st.sampled_from([1, 7, 64, 256]),
    episode_id=st.sampled_from([0, 1, 300]),
)
def test_the_compiled_codec_writes_the_python_writers_bytes(
    seed: int, n: int, k: int, big: bool, background: int | None, policy: float,
    chunk: int, batch: int, episode_id: int,
) -> None:  # fmt: skip
    _compiled()
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, n))  # (N > M)
    frames = [_frame(rng, n, m, 30, i, big) for i in range(k)]
    if background is not None:
        frames = [_with_background(rng, f, background) for f in frames]
    extras = _extras(rng, frames, policy)
    more = [_frame(rng, n, m, 30, i, big) for i in range(5)]
    _both([(episode_id, frames, extras), (episode_id + 1, more, [{}] * 5)], chunk, batch)


def _other_layouts(rng: np.random.Generator) -> list[StepFrame]:
    frames = []
    for i in range(40):
        f = _with_background(rng, _frame(rng, 5, 3, 20, i, True), 17)
        if i % 4 == 1:  # float64 and int64 arrays (cast as numpy casts them)
            f = dataclasses.replace(
                f, pursuer_pos=f.pursuer_pos.astype(np.float64) + 1e-9,
                pursuer_lane=f.pursuer_lane.astype(np.int64), bv=f.bv.astype(np.int64),
                evader_captured=f.evader_captured.astype(np.uint8) * 2,  # (true is 1)
                background_xy=rng.normal(0, 1e3, (17, 2)),
            )  # fmt: skip
        if i % 4 == 2:  # views that are not contiguous
            f = dataclasses.replace(
                f, pursuer_xy=np.asfortranarray(f.pursuer_xy),
                pursuer_speed=np.repeat(f.pursuer_speed, 2)[::2],
                background_xy=np.ascontiguousarray(f.background_xy.T).T,
            )  # fmt: skip
        frames.append(f)
    return frames


def test_other_dtypes_and_strided_arrays_give_the_same_bytes() -> None:
    _compiled()
    rng = np.random.default_rng(5)
    frames = _other_layouts(rng)
    _both([(3, frames, _extras(rng, frames, 0.5))], 2000, 256)


def test_a_frame_the_codec_does_not_read_is_written_by_python_from_there(tmp_path: Path) -> None:
    _compiled()
    rng = np.random.default_rng(6)
    frames = [_with_background(rng, _frame(rng, 4, 2, 10, i, False), 9) for i in range(30)]
    frames[11] = dataclasses.replace(
        frames[11], pursuer_reward=frames[11].pursuer_reward.astype(np.float16)
    )
    frames[20] = dataclasses.replace(
        frames[20], background_xy=frames[20].background_xy.astype(np.float16)
    )
    data = _both([(1, frames, _extras(rng, frames, 0.3))], 1500, 256)
    lib = _compiled()
    rows, seqs = np.empty(9, np.uint64), np.zeros(3, np.int64)

    def append(frame: StepFrame) -> tuple[int, int, bool]:
        return lib.append(bytearray(), rows, 0, frame, 0, 1, 0, (2, 3, 4), seqs, None,
                          stepcodec.capture_tail, 1 << 30)  # fmt: skip

    assert append(frames[10]) == (2, 3, False)  # both messages
    assert append(frames[11]) == (0, 0, False)  # declined at its Step
    assert append(frames[20]) == (1, 1, False)  # its Step, not its Background
    path = tmp_path / "log.mcap"
    path.write_bytes(data)
    assert [e.frames for e in open_run(path).episodes] == [30]  # (read back whole)


def test_the_chunk_closes_after_the_message_that_fills_it() -> None:
    """The codec stops after the message that passes the room it is given, as
    ``McapWriter.add_message`` closes a chunk after it."""
    lib = _compiled()
    rng = np.random.default_rng(8)
    frames = [_with_background(rng, _frame(rng, 3, 2, 8, i + 1, False), 5) for i in range(6)]
    rows = np.empty(3 * 15, np.uint64)

    def play(room: int, seqs: np.ndarray) -> tuple[bytearray, int, list[tuple[int, bool]]]:
        buf, n, stops = bytearray(), 0, []
        for f in frames:
            n, part, full = lib.append(buf, rows, n, f, 0, 0, 0, (2, 3, 4), seqs, None,
                                       stepcodec.capture_tail, room)  # fmt: skip
            stops.append((part, full))
            if full:
                break
        return buf, n, stops

    whole, n, stops = play(1 << 30, np.zeros(3, np.int64))
    assert n == 12 and stops == [(3, False)] * 6
    index = rows[: 3 * n].reshape(n, 3).copy()
    assert index[:, 0].tolist() == [2, 3] * 6
    assert index[:, 1].tolist() == [s * 10**9 for s in range(1, 7) for _ in (0, 1)]
    assert int(index[0, 2]) == 0 and (np.diff(index[:, 2].astype(np.int64)) > 31).all()
    room = int(index[4, 2])  # the 5th record starts here: it is the one that passes
    seqs = np.zeros(3, np.int64)
    cut, n, stops = play(room, seqs)
    assert stops == [(3, False), (3, False), (1, True)]  # frame 2's Step, then full
    assert n == 5 and cut == whole[: int(index[5, 2])]
    assert seqs.tolist() == [3, 2, 0]


def test_the_library_writes_the_schemas_field_numbers() -> None:
    lib = _compiled()
    assert lib.layout() == stepcodec.schema_layout()
    for message, fields in stepcodec._LAYOUT:
        assert set(fields) == {f.name for f in MESSAGES[message].DESCRIPTOR.fields}, message


def test_the_python_path_where_the_codec_cannot_be_built(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, no_compiler: Path
) -> None:
    monkeypatch.setenv("PEPCRL_FASTPATH", "auto")
    assert stepcodec.library() is None
    assert stepcodec.status().startswith("Python (false failed")
    rng = np.random.default_rng(2)
    frames = [_frame(rng, 3, 2, 8, i, False) for i in range(4)]
    (tmp_path / "log.mcap").write_bytes(_log([(0, frames, [{}] * 4)], 1 << 20, 256))
    assert [e.frames for e in open_run(tmp_path / "log.mcap").episodes] == [4]
    monkeypatch.setenv("PEPCRL_FASTPATH", "on")
    with pytest.raises(FastPathError, match="step codec failed"):
        stepcodec.library()
    assert not list(no_compiler.glob("*.so"))  # nothing half-built left
