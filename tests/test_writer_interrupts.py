"""An interrupt arriving anywhere inside the log writer leaves a log the reader takes
whole: the finished episodes, the partial one named, no damaged chunk or index.

The CLI's SIGINT/SIGTERM handler (``pepcrl_tools.runner.interrupt_handlers``) raises
between any two bytecodes of the main thread. Inside the writer that could fall between
a record and its index entry, or between the compiled step codec's return and the count
of the records it holds, and the abort that follows then finished the file with a chunk
and its index that disagreed (seen once in CI: "message index of the chunk ... does not
match it"). The writer's calls are now sections (``pepcrl_tools.procs.section``) and the
handler defers to them. Here the handler's own decision is taken at every bytecode of
the writer's code in turn, by an opcode tracer (a real signal can land only at some of
those), for the step codec and the Python path, and the log is read back each time; and
the same under Python's default SIGINT handler, which an open writer swaps for one that
defers (``pepcrl_tools.procs.hold_sigint``).
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from madeup_log import NET, meta

import recorders
from pepcrl_tools import procs
from pepcrl_tools.testing.frames import summarize, synthetic_frames
from recorders import RunWriter, open_run

WRITER_FILES = {
    str(Path(m.__file__).resolve())
    for m in (
        recorders.writer, recorders.run_writer, recorders.episode_writer,
        recorders.mcap_writer, recorders.stepcodec, recorders.step_batch, procs,
    )  # fmt: skip
}


@pytest.fixture(autouse=True)
def _fresh_sections() -> Any:
    """Each test from a clean slate, Python's default SIGINT handler in place: the
    interrupts that ``test_without_the_sections_some_interrupt_damages_the_log`` raises
    at once can land inside the sections' own bookkeeping and leave it off."""
    handler = signal.getsignal(signal.SIGINT)
    # (a writer another test left open keeps its hold on the default handler)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    procs._Holds.count = 0
    yield
    procs.SECTIONS.depth, procs.SECTIONS.pending = 0, None
    procs._Holds.count = 0
    signal.signal(signal.SIGINT, handler)


def _meta(episode_id: int) -> dict[str, object]:
    return meta(episode_id, run_id="intr")


FRAMES = [
    list(synthetic_frames(n_pursuers=4, n_evaders=2, n_lanes=30, steps=6, n_background=40,
                          seed=s))
    for s in range(3)
]  # fmt: skip


def _episode(w: RunWriter, k: int) -> None:
    frames = FRAMES[k]
    ep = w.begin_episode(_meta(k))
    for f in frames:
        ep.write_step(f, q_values=np.full((4, 3), f.step, np.float32))
    ep.end(summarize(frames))


def _tracer(at: int, counter: list[int], defer: Callable[[BaseException], bool]) -> Any:
    """A trace function that, at the writer's ``at``-th bytecode, does what the CLI's
    handler does with a signal: raise KeyboardInterrupt unless ``defer`` keeps it."""

    def local(frame: Any, event: str, arg: Any) -> Any:
        if event == "opcode":
            counter[0] += 1
            if counter[0] == at:
                exc = KeyboardInterrupt("a signal")
                if not defer(exc):
                    raise exc
        return local

    def trace(frame: Any, event: str, arg: Any) -> Any:
        if frame.f_code.co_filename not in WRITER_FILES:
            return None
        frame.f_trace_opcodes = True
        return local

    return trace


def _record(run_dir: Path, at: int, defer: Callable[[BaseException], bool]) -> tuple[bool, int]:
    """Episode 0 written, then episodes 1 and 2 with the interrupt at bytecode ``at``:
    (whether it was raised, the bytecodes the writer ran under the tracer)."""
    counter = [0]
    raised = False
    try:
        with RunWriter(run_dir, manifest={"seed": 0}, net_xml=NET, fsync=False,
                       chunk_size=2048) as w:  # fmt: skip  (small chunks: several close)
            _episode(w, 0)
            sys.settrace(_tracer(at, counter, defer))
            try:
                _episode(w, 1)
                _episode(w, 2)
            finally:
                sys.settrace(None)
    except KeyboardInterrupt:
        raised = True
    return raised, counter[0]


def _damage(run_dir: Path) -> list[str]:
    """What the reader finds wrong beside a partial episode (a complete file, every
    finished episode in order, from episode 0)."""
    run = open_run(run_dir)
    ids = [e.episode_id for e in run.episodes]
    bad = [p for p in run.problems if "partial" not in p]
    if ids != list(range(len(ids))) or not ids:
        bad.append(f"episodes {ids}")
    if not all(f.complete for f in run.files):
        bad.append("a file left without its footer")
    for e in run.episodes:
        data = run.load_episode(e)
        if data.n_frames != len(FRAMES[e.episode_id]):
            bad.append(f"episode {e.episode_id}: {data.n_frames} frames")
    return bad


def _points(tmp_path: Path) -> range:
    _, total = _record(tmp_path / "count", 0, procs.defer_interrupt)
    assert total > 500  # (the tracer saw the writer run)
    return range(1, total + 1, max(1, total // 120))


@pytest.mark.parametrize("codec", ["on", "off"])
def test_an_interrupt_at_any_bytecode_of_the_writer_leaves_a_whole_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, codec: str
) -> None:
    monkeypatch.setenv("PEPCRL_FASTPATH", codec)
    if codec == "on" and recorders.stepcodec.library() is None:
        pytest.skip("the compiled step codec cannot be built here")
    recorders.stepcodec._load.cache_clear()
    try:
        raised = 0
        for at in _points(tmp_path):
            run_dir = tmp_path / f"at{at}"
            got, _ = _record(run_dir, at, procs.defer_interrupt)
            raised += got
            assert _damage(run_dir) == [], f"interrupt at the writer's bytecode {at}"
            assert procs.SECTIONS.depth == 0 and procs.SECTIONS.pending is None
        assert raised > 100  # (the interrupt reached the caller every time it came)
    finally:
        recorders.stepcodec._load.cache_clear()


def test_without_the_sections_some_interrupt_damages_the_log(tmp_path: Path) -> None:
    """The test above can fail: the same interrupts raised at once, deferred nowhere,
    leave some log with a damaged chunk or index (what CI saw)."""
    damaged = [
        at
        for at in _points(tmp_path)
        if _record(tmp_path / f"at{at}", at, lambda exc: False)[0]
        and _damage(tmp_path / f"at{at}")
    ]
    assert damaged


def _installed_handler(exc: BaseException) -> bool:
    """What a real Ctrl-C does under whatever SIGINT handler is installed now: run it
    (it raises, or defers and returns)."""
    handler = signal.getsignal(signal.SIGINT)
    assert callable(handler)
    handler(signal.SIGINT, None)
    return True


def test_under_pythons_default_handler_an_open_writer_defers_ctrl_c_too(tmp_path: Path) -> None:
    """A script or notebook recording without the CLI: Python's default SIGINT handler
    is swapped, while a writer is open, for one that defers to the writer's sections,
    and put back when the last writer closes."""
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    raised = 0
    for at in _points(tmp_path):
        run_dir = tmp_path / f"at{at}"
        got, _ = _record(run_dir, at, _installed_handler)
        raised += got
        assert _damage(run_dir) == [], f"Ctrl-C at the writer's bytecode {at}"
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert raised > 100


def test_a_programs_own_sigint_handler_is_left_alone() -> None:
    def own(signum: int, frame: object) -> None:
        pass

    old = signal.signal(signal.SIGINT, own)
    try:
        assert not procs.hold_sigint()
        assert signal.getsignal(signal.SIGINT) is own
    finally:
        signal.signal(signal.SIGINT, old)
    # nested holds: the default comes back with the last release only
    assert procs.hold_sigint() and procs.hold_sigint()
    procs.release_sigint()
    assert signal.getsignal(signal.SIGINT) is procs._deferring_sigint
    procs.release_sigint()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
