"""Fuzzing the reader with damaged copies of real logs (Hypothesis).

Properties, for random truncations and random byte flips of a recorded evaluation file
and of a training file (learner records, checkpoints):

* the reader raises nothing but :class:`recorders.LogError`;
* every episode whose bytes are intact is still read: no flip inside its byte range
  (``byte_start``..``byte_end``: its meta chunk to its summary chunk), or, cut short, its
  whole range before the cut; only damage to the file's first record pair (header and
  metadata, about 100 bytes) may cost the whole file;
* every episode read is the one recorded: same steps and success, and its frames read
  back equal to those of the undamaged file.

``HYPOTHESIS_PROFILE=slow`` runs 25 times the default number of cases.
Default: 30 + 30 truncations, 40 + 40 flip sets, 15 flip-and-cut, 20 junk files.
"""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path

import pytest
from fuzzing import examples
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from pepcrl_tools.cli.main import app
from recorders import LogError, open_run, scan_file

runner = CliRunner()


class Log:
    """A real log file and what its undamaged copy holds."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.data = path.read_bytes()
        info = scan_file(path)
        assert not info.problems and info.complete
        self.episodes = {(e.episode_id, e.clock_start): e for e in info.episodes}
        run = open_run(path)
        self.frames = {(e.episode_id, e.clock_start): _digest(run.load_episode(e))
                       for e in run.episodes}  # fmt: skip
        self.head_end = _head_end(self.data)
        self.first_chunk = min(e.byte_start for e in info.episodes)


def _head_end(data: bytes) -> int:
    """End of the header and metadata records (the file's single points of failure)."""
    off = 8
    for _ in range(2):
        off += 9 + int.from_bytes(data[off + 1 : off + 9], "little")
    return off


def _digest(ep) -> str:  # type: ignore[no-untyped-def]
    h = hashlib.sha256()
    for name in ("step", "pursuer_lane", "pursuer_xy", "pursuer_action", "evader_xy", "bv"):
        h.update(getattr(ep, name).tobytes())
    for extra in (ep.q_values, ep.attention):
        if extra is not None:
            h.update(extra.tobytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Log]:
    root = tmp_path_factory.mktemp("fuzzlogs")
    res = runner.invoke(app, ["record", "--map", "tiny", "--scenario", "P2-E1", "--episodes",
                              "10", "--seed", "9", "--out", str(root / "eval")])  # fmt: skip
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["record", "--map", "tiny", "--scenario", "P2-E1", "--algo",
                              "pepcrl", "--epochs", "1", "--updates-per-epoch", "3",
                              "--max-steps", "60", "--test-episodes", "2", "--seed", "2",
                              "--out", str(root / "train")])  # fmt: skip
    assert res.exit_code == 0, res.output
    return {
        "eval": Log(root / "eval" / "part-00000.mcap"),
        "train": Log(root / "train" / "part-00000.mcap"),
    }


def _check(log: Log, damaged: bytes, intact: set[tuple[int, int]], tmp: Path) -> None:
    path = tmp / "damaged.mcap"
    path.write_bytes(damaged)
    try:
        info = scan_file(path)
    except LogError as exc:
        assert str(exc) and "\n" not in str(exc).strip()
        assert not intact, f"{len(intact)} intact episodes lost: {exc}"
        return
    got = {(e.episode_id, e.clock_start): e for e in info.episodes}
    assert intact <= set(got), sorted(intact - set(got))
    run = open_run(path)
    for key, ref in got.items():
        want = log.episodes[key]
        assert (ref.steps, ref.success, ref.frames) == (want.steps, want.success, want.frames)
        assert _digest(run.load_episode(ref)) == log.frames[key]
    # learner records read without error too (whatever survived)
    list(run.updates())
    list(run.checkpoints())


@given(data=st.data())
@settings(max_examples=examples(30))
@pytest.mark.parametrize("which", ["eval", "train"])
def test_truncations(logs, tmp_path, which, data) -> None:  # type: ignore[no-untyped-def]
    log = logs[which]
    cut = data.draw(st.integers(0, len(log.data)), label="cut")
    intact = {k for k, e in log.episodes.items() if e.byte_end <= cut}
    _check(log, log.data[:cut], intact, tmp_path)


@given(data=st.data())
@settings(max_examples=examples(40))
@pytest.mark.parametrize("which", ["eval", "train"])
def test_byte_flips(logs, tmp_path, which, data) -> None:  # type: ignore[no-untyped-def]
    log = logs[which]
    n = len(log.data)
    # flips anywhere, or clustered in one region (a bad sector), 1 to 4 of them
    base = data.draw(st.integers(0, n - 1), label="at")
    spread = data.draw(st.sampled_from([0, 16, 4096, n]), label="spread")
    offsets = data.draw(st.lists(st.integers(0, spread), min_size=1, max_size=4), label="offs")
    flips = {(base + o) % n: data.draw(st.integers(1, 255), label="mask") for o in offsets}
    damaged = bytearray(log.data)
    for at, mask in flips.items():
        damaged[at] ^= mask
    if any(at < log.head_end for at in flips):
        intact: set[tuple[int, int]] = set()  # the file's own header: all may be lost
    else:
        intact = {k for k, e in log.episodes.items()
                  if not any(e.byte_start <= at < e.byte_end for at in flips)}  # fmt: skip
    _check(log, bytes(damaged), intact, tmp_path)


def _chunk_starts(data: bytes) -> list[int]:
    """Offsets of the top-level chunk records of an undamaged file."""
    out, off = [], 8
    while off + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, off)
        if op == 0x06:
            out.append(off)
        elif op == 0x0F:  # data end: the summary section follows
            break
        off += 9 + length
    return out


@pytest.mark.parametrize("which", ["eval", "train"])
def test_a_flipped_chunk_length_costs_only_that_chunks_episodes(logs, tmp_path, which) -> None:  # type: ignore[no-untyped-def]
    """Bits of every chunk's length field, flipped one at a time, lose no other episode.

    Found by test_byte_flips: loading an episode skips the chunks before its byte range
    undecompressed, and followed a flipped length of one of them into the chunks after
    it; the resync from there passed over the next episodes' chunks, which the scan
    (decompressing every chunk) still reported intact, and they loaded with no frames."""
    log = logs[which]
    starts = _chunk_starts(log.data)
    assert len(starts) > len(log.episodes)  # meta, frames and summary chunks per episode
    for at in starts:
        for byte in (at + 1, at + 2, at + 3):  # the length's low bytes: a plausible end
            for mask in (0x08, 0x20, 0x80):
                damaged = bytearray(log.data)
                damaged[byte] ^= mask
                intact = {k for k, e in log.episodes.items()
                          if not e.byte_start <= byte < e.byte_end}  # fmt: skip
                _check(log, bytes(damaged), intact, tmp_path)


@given(data=st.data())
@settings(max_examples=examples(15))
def test_flip_then_cut(logs, tmp_path, data) -> None:  # type: ignore[no-untyped-def]
    log = logs["eval"]
    n = len(log.data)
    cut = data.draw(st.integers(log.first_chunk, n), label="cut")
    at = data.draw(st.integers(log.head_end, n - 1), label="at")
    damaged = bytearray(log.data)
    damaged[at] ^= data.draw(st.integers(1, 255), label="mask")
    intact = {k for k, e in log.episodes.items()
              if e.byte_end <= cut and not e.byte_start <= at < e.byte_end}  # fmt: skip
    _check(log, bytes(damaged[:cut]), intact, tmp_path)


@given(junk=st.binary(max_size=512))
@settings(max_examples=examples(20))
def test_random_bytes_and_foreign_files(tmp_path, junk) -> None:  # type: ignore[no-untyped-def]
    for data in (junk, b"\x89MCAP0\r\n" + junk):
        path = tmp_path / "junk.mcap"
        path.write_bytes(data)
        try:
            info = scan_file(path)
        except LogError:
            continue
        assert not info.episodes
