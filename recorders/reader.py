"""Read pursuit logs back: the one loader that knows the schema.

``open_run(path)`` takes a run folder (``manifest.json`` + ``*.mcap``) or one ``.mcap``
file. It lists the *complete* episodes (meta and summary both on disk) and says in
``problems`` what it dropped: partial episodes (named), files cut short, corrupt files.

The file walker here reads MCAP records itself rather than through ``mcap.reader``, so
it can tell a file that merely ends early (a crash: every record before the cut is
kept) from one that is damaged, and recover from damage one chunk at a time. A chunk
that fails its CRC or decompression, or a record that does not parse, is skipped up to
the next chunk found after it: only the episodes with a message in the skipped range
are dropped, and ``FileInfo.damaged`` and ``problems`` name them with the byte range.
Damage that costs no message is reported too: a message index that does not match its
chunk, an attachment (the map) or a summary section that fails its CRC. Opened alone,
a file that is not MCAP, not ours, or from a newer schema major raises a one-line
:class:`LogError` naming it; in a run folder the file goes into ``problems`` and the
other files' episodes are kept.
"""

from __future__ import annotations

import bisect
import contextlib
import json
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import zstandard

from pepcrl_tools.sim.types import Capture, StepFrame
from recorders.errors import LogError
from recorders.schema import (
    MESSAGES,
    METADATA_NAME,
    NET_ATTACHMENT,
    SCHEMA_MAJOR,
    SCHEMA_VERSION,
    TOPICS,
    parse_version,
)

MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x04, 0x05, 0x06
_OP_MESSAGE_INDEX, _OP_ATTACHMENT, _OP_METADATA, _OP_DATA_END = 0x07, 0x09, 0x0C, 0x0F
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")
_NS = 1_000_000_000


# ---------------------------------------------------------------------------------------
# records
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, eq=False)
class EpisodeRef:
    """A complete episode in a log: its meta and summary (no frames)."""

    run_id: str
    episode_id: int
    file: Path
    kind: str
    epoch: int
    seed: int
    map_name: str
    map_sha256: str
    scenario: str
    n_pursuers: int
    n_evaders: int
    algo: str
    steps: int
    """Decision steps taken (the summary's ``steps``)."""
    success: bool
    reward_per_agent: np.ndarray
    """float32 (N,): each pursuer's summed reward."""
    captures: tuple[Capture, ...]
    teleports: int
    agent_teleports: int
    detail: str = "full"
    sim_config: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    pursuer_still_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    """int32 (N,): steps each pursuer stood still (schema 1.2; zeros in older files)."""
    evader_still_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    """int32 (M,): steps each evader stood still before its capture (1.2; zeros before)."""
    collisions: int = 0
    """Collisions SUMO reported (schema 1.2; 0 in older files)."""
    agent_collisions: int = 0
    """Of those, collisions of pursuers or evaders (schema 1.2; 0 in older files)."""
    background_unjams: int = 0
    """Background vehicles taken out of jams (schema 1.2; 0 in older files)."""
    sumo_warnings: int = 0
    """Warnings SUMO wrote, kept in RUN/sumo-warnings (schema 1.2; 0 in older files)."""
    schema_version: str = SCHEMA_VERSION
    frames: int = 0
    """Frames recorded (step 0 included)."""
    clock_start: int = 0
    """Run step clock of its first record (log_time / 1e9)."""
    clock_end: int = 0
    byte_start: int = 0
    """Offset in its file of the chunk holding its meta."""
    byte_end: int = 0
    """End offset of the chunk holding its summary: its messages lie in between."""


@dataclass(kw_only=True, eq=False)
class EpisodeData:
    """One episode's frames stacked over ``T1 = frames`` (step 0 is the reset state)."""

    ref: EpisodeRef
    step: np.ndarray
    """int32 (T1,)."""
    sim_time: np.ndarray
    """float64 (T1,)."""
    pursuer_lane: np.ndarray
    pursuer_pos: np.ndarray
    pursuer_xy: np.ndarray
    pursuer_speed: np.ndarray
    pursuer_angle: np.ndarray
    pursuer_action: np.ndarray
    pursuer_reward: np.ndarray
    pursuer_target: np.ndarray
    pursuer_distance: np.ndarray
    evader_lane: np.ndarray
    evader_pos: np.ndarray
    evader_xy: np.ndarray
    evader_speed: np.ndarray
    evader_angle: np.ndarray
    evader_captured: np.ndarray
    bv: np.ndarray
    """int16 (T1, L)."""
    captures: list[tuple[Capture, ...]]
    """Per frame, the captures detected in the step that led to it."""
    teleports: np.ndarray
    agent_teleports: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    background_xy: list[np.ndarray | None] | None = None
    """Per frame (B, 2) float32 where recorded; None if no frame has it."""
    q_values: np.ndarray | None = None
    """float32 (T1, N, A); NaN rows for frames without it."""
    attention: np.ndarray | None = None
    """float32 (T1, N, M)."""
    feature: np.ndarray | None = None
    """float32 (T1, D)."""
    action_probs: np.ndarray | None = None
    """float32 (T1, N, A): an actor's action probabilities (schema 1.2; NaN rows for
    frames without them)."""
    values: np.ndarray | None = None
    """float32 (T1, N): a critic's value estimate per pursuer (schema 1.2)."""

    @property
    def n_frames(self) -> int:
        return int(self.step.shape[0])

    def frame(self, i: int) -> StepFrame:
        """Frame ``i`` rebuilt as the :class:`StepFrame` that was recorded."""
        bg = self.background_xy[i] if self.background_xy is not None else None
        return StepFrame(
            step=int(self.step[i]),
            sim_time=float(self.sim_time[i]),
            pursuer_lane=self.pursuer_lane[i].copy(),
            pursuer_pos=self.pursuer_pos[i].copy(),
            pursuer_xy=self.pursuer_xy[i].copy(),
            pursuer_speed=self.pursuer_speed[i].copy(),
            pursuer_angle=self.pursuer_angle[i].copy(),
            pursuer_action=self.pursuer_action[i].copy(),
            pursuer_reward=self.pursuer_reward[i].copy(),
            pursuer_target=self.pursuer_target[i].copy(),
            pursuer_distance=self.pursuer_distance[i].copy(),
            evader_lane=self.evader_lane[i].copy(),
            evader_pos=self.evader_pos[i].copy(),
            evader_xy=self.evader_xy[i].copy(),
            evader_speed=self.evader_speed[i].copy(),
            evader_angle=self.evader_angle[i].copy(),
            evader_captured=self.evader_captured[i].copy(),
            bv=self.bv[i].copy(),
            background_xy=None if bg is None else bg.copy(),
            captures=self.captures[i],
            teleports=int(self.teleports[i]),
            agent_teleports=int(self.agent_teleports[i]),
            terminated=bool(self.terminated[i]),
            truncated=bool(self.truncated[i]),
        )


@dataclass(frozen=True, kw_only=True, eq=False)
class UpdateRecord:
    """One agent's DQN update from ``/learner/update``."""

    file: Path
    clock: int
    update: int
    epoch: int
    agent: int
    pn_scores: np.ndarray
    sampling_probs: np.ndarray
    chosen_ids: np.ndarray
    beta: float
    is_weights: np.ndarray
    dqn_loss: float
    epsilon: float
    target_loss: float = 0.0
    """The W_g target-selection loss (schema 1.1; 0 in older files)."""
    actor_loss: float = 0.0
    """A baseline's actor (policy) loss (schema 1.2; 0 in older files and for DQN)."""
    entropy: float = 0.0
    """A baseline's policy entropy over the update (schema 1.2)."""
    losses: dict[str, float] = field(default_factory=dict)
    """Further named figures of a baseline's update (schema 1.2; empty in older files)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class PNUpdateRecord:
    """One PN update from ``/learner/pn``."""

    file: Path
    clock: int
    update: int
    epoch: int
    delta_r: np.ndarray
    pn_loss: float


@dataclass(frozen=True, kw_only=True)
class CheckpointRecord:
    """A checkpoint from ``/learner/checkpoint``."""

    file: Path
    clock: int
    epoch: int
    agent: int
    sha256: str
    path: str


@dataclass(kw_only=True)
class ChannelStats:
    topic: str
    messages: int = 0
    bytes: int = 0
    """Uncompressed payload bytes."""


@dataclass(kw_only=True)
class FileInfo:
    """What a scan of one file found."""

    path: Path
    size: int
    schema_version: str = ""
    run_id: str = ""
    has_net: bool = False
    complete: bool = False
    """The file ends with its footer (closed cleanly)."""
    cut_at: int | None = None
    """Byte offset of the first record that runs past the end (a truncated file)."""
    episodes: list[EpisodeRef] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    channels: dict[str, ChannelStats] = field(default_factory=dict)
    step_frames: int = 0
    last_clock: int = -1
    """Largest run clock of any message read (-1: none)."""
    collected: list[tuple[EpisodeRef, Any]] = field(default_factory=list)
    """What ``scan_file(..., collect=)`` built for each complete episode."""
    damaged: list[Damage] = field(default_factory=list)
    """Damaged byte ranges, in file order, with the episodes each one cost."""


# ---------------------------------------------------------------------------------------
# the record walker
# ---------------------------------------------------------------------------------------
class _Corrupt(Exception):
    pass


def _str(buf: bytes | memoryview, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    if off + n > len(buf):
        raise _Corrupt(f"string at byte {off} runs past its record")
    return bytes(buf[off : off + n]).decode("utf-8"), off + n


def _map(buf: bytes | memoryview, off: int) -> tuple[dict[str, str], int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    end = off + n
    out: dict[str, str] = {}
    while off < end:
        k, off = _str(buf, off)
        v, off = _str(buf, off)
        out[k] = v
    return out, end


Visitor = Callable[[str, int, int, memoryview], None]
"""(topic, log_time, sequence, data) for each message."""


@dataclass
class Damage:
    """A damaged byte range of a log file, and the episodes it cost."""

    start: int
    """First damaged byte (the start of the record that failed)."""
    end: int
    """One past the last byte skipped (where reading resumed, or the end of the data)."""
    reason: str
    episodes: list[int] = field(default_factory=list)
    """Ids of the episodes dropped because a message of theirs was in the range."""
    what: str = "chunk"
    """chunk (messages lost), index, attachment, summary, header or metadata (no
    message lost: only what other tools use to seek, or the attached map)."""

    def describe(self, path: Path) -> str:
        if self.what == "chunk":
            lost = (
                "episodes " + ", ".join(map(str, sorted(set(self.episodes)))) + " dropped"
                if self.episodes
                else "no complete episode lost"
            )
        else:
            lost = f"the {self.what} only, no message lost"
        return f"{path}: bytes {self.start}-{self.end} damaged ({self.reason}); {lost}"


@dataclass
class _Walk:
    """Everything outside messages that a walk collects."""

    topics: dict[int, str] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    net_xml: bytes | None = None
    complete: bool = False
    cut_at: int | None = None
    only: frozenset[str] | None = None
    """Topics whose messages are delivered (None: all)."""
    damaged: list[Damage] = field(default_factory=list)
    on_damage: Callable[[Damage], None] | None = None
    """Called when a damaged range is met, in file order among the messages."""
    chunk_at: tuple[int, int] = (0, 0)
    """Byte range of the chunk whose messages are being delivered."""
    verify: bool = False
    """Check message indexes, the attachment CRC and the summary CRC too (a scan)."""
    data_end: bool = False
    """The data-end record was read: what follows is the summary section."""
    _index: dict[int, list[tuple[int, int]]] | None = None
    _index_left: set[int] = field(default_factory=set)

    def damage(self, start: int, end: int, reason: str, what: str = "chunk") -> None:
        last = self.damaged[-1] if self.damaged else None
        if last is not None and last.what == what and last.end >= start:
            last.end = max(last.end, end)
            return
        d = Damage(start=start, end=end, reason=reason, what=what)
        self.damaged.append(d)
        if self.on_damage is not None:
            self.on_damage(d)


_CHUNK_SIGNATURES = (b"\x04\x00\x00\x00zstd", b"\x03\x00\x00\x00lz4")
_CHUNK_HEAD = 1 + 8 + _CHUNK.size  # opcode, length, start/end time, size, crc
_MAX_CHUNK_BYTES = 1 << 30
"""A chunk claiming more uncompressed bytes than this is damaged (the writer makes 1 MiB
chunks); the bound keeps a flipped size field from asking for terabytes."""


def _resync(data: bytes, start: int) -> int | None:
    """Offset of the next plausible chunk record at or after ``start``: its compression
    string is found, and its opcode sits where that string says it should. The caller
    then reads it as any record, so a false match is damage like any other."""
    best: int | None = None
    for sig in _CHUNK_SIGNATURES:
        at = start + _CHUNK_HEAD
        while True:
            hit = data.find(sig, at)
            if hit < 0 or (best is not None and hit - _CHUNK_HEAD >= best):
                break
            cand = hit - _CHUNK_HEAD
            if data[cand] == _OP_CHUNK:
                best = cand
                break
            at = hit + 1
    return best


def _footer(data: bytes) -> tuple[int, int, int] | None:
    """(footer offset, summary start, summary CRC) of a file that ends with a well-formed
    footer and the closing magic; None otherwise."""
    at = len(data) - 8 - 29
    if at < 8 or data[-8:] != MAGIC or data[at] != _OP_FOOTER:
        return None
    length, summary_start, _offsets, crc = struct.unpack_from("<QQQI", data, at + 1)
    if length != 20 or summary_start > at:
        return None
    return at, summary_start, crc


def _summary_channels(w: _Walk, data: bytes) -> None:
    """The channel records of the summary section, for a file whose first chunk (which
    holds them in the data section) is damaged."""
    foot = _footer(data)
    if foot is None or not foot[1]:
        return
    buf = memoryview(data)
    off = foot[1]
    with contextlib.suppress(struct.error, UnicodeDecodeError, _Corrupt):
        while off + 9 <= foot[0]:
            op, length = _REC.unpack_from(buf, off)
            end = off + 9 + length
            if end > foot[0]:
                break
            if op == _OP_CHANNEL:
                _channel(w, buf[off + 9 : end])
            off = end


def _walk(
    path: Path,
    data: bytes,
    on_message: Visitor,
    *,
    byte_range: tuple[int, int] | None = None,
    stop_after_header: bool = False,
    only: Iterable[str] | None = None,
    w: _Walk | None = None,
) -> _Walk:
    """Walk the top-level records of an MCAP file held in ``data``.

    Messages go to ``on_message``; chunks that start outside ``byte_range`` (inclusive)
    are skipped undecompressed. A record that runs past the end of an unclosed file sets
    ``cut_at`` (a crash). Damage (a chunk failing its CRC or decompression, a record that
    does not parse, an unknown opcode) is recorded in ``w.damaged`` and skipped: reading
    goes on at the next chunk found after the damaged record, so one bad chunk costs only
    the messages in it. Only a file whose first bytes are not MCAP raises :class:`LogError`.
    """
    if w is None:
        w = _Walk()
    w.only = None if only is None else frozenset(only)
    head = data[:8]
    if head != MAGIC:
        # a flip in the magic alone leaves the rest of the file readable; anything that
        # is not close to the MCAP magic is another kind of file
        same = sum(a == b for a, b in zip(head, MAGIC, strict=False))
        if same < 5 or len(data) < 9 or data[8] != 0x01:
            raise LogError(f"{path}: not an MCAP file (bad magic)")
        w.damage(0, 8, "bad leading magic", what="header")
    buf = memoryview(data)
    size = len(data)
    off = 8
    # A file that ends with the closing magic was finished: a record running past its
    # end is damage, not a crash.
    closed = size >= 16 and data[-8:] == MAGIC
    lo, hi = byte_range if byte_range is not None else (0, size)
    while True:
        if off + 9 > size:
            w.cut_at = off
            break
        op, length = _REC.unpack_from(buf, off)
        body_start = off + 9
        end = body_start + length
        reason = None
        if end > size:
            # the end of a file that was never closed: a crash cut the last record, unless
            # whole chunks follow (then the length field itself is damaged)
            if not closed and _resync(data, off + 1) is None:
                w.cut_at = off
                break
            reason = f"record at byte {off} runs past the end of the file"
        elif not 0x01 <= op <= 0x0F:
            reason = f"unknown record opcode {op:#x} at byte {off}"
        else:
            try:
                if op != _OP_MESSAGE_INDEX:
                    _index_done(w, path)
                if op == _OP_CHUNK:
                    if stop_after_header:
                        break
                    # the first chunk also holds the channel records: never skip it
                    if not w.topics or lo <= off <= hi:
                        _chunk(w, buf, off, end, on_message)
                elif op == _OP_MESSAGE_INDEX:
                    if w.verify:
                        _check_index(w, buf, off, end)
                elif op == _OP_CHANNEL:
                    _channel(w, buf[body_start:end])
                elif op == _OP_MESSAGE:
                    w.chunk_at = (off, end)
                    _message(w, buf[body_start:end], on_message)
                elif op == _OP_METADATA:
                    try:
                        name, p = _str(buf, body_start)
                        w.metadata[name], _ = _map(buf, p)
                    except (_Corrupt, struct.error, UnicodeDecodeError):
                        w.damage(off, end, "metadata record does not parse", what="metadata")
                elif op == _OP_ATTACHMENT:
                    _attachment(w, buf, off, end)
                    if stop_after_header and w.net_xml is not None:
                        break
                elif op == _OP_DATA_END:
                    w.data_end = True
                elif op == _OP_FOOTER:
                    if bytes(buf[end : end + 8]) != MAGIC:
                        raise _Corrupt("footer is not followed by the closing magic")
                    w.complete = True
                    if w.verify:
                        _check_summary(w, data, off)
                    break
                off = end
                continue
            except _Corrupt as exc:
                reason = str(exc)
            except LogError:
                raise
            except (struct.error, UnicodeDecodeError, IndexError, ValueError) as exc:
                reason = f"malformed record at byte {off}: {exc}"
        # damage: skip to the next chunk; without one, to the summary section
        nxt = _resync(data, off + 1)
        if nxt is None:
            foot = _footer(data)
            if foot is not None and foot[1] > off:
                nxt = foot[1]
            elif foot is not None and foot[0] > off:
                nxt = foot[0]
        w.damage(off, size if nxt is None else nxt, reason, what=_what(w, op, off))
        if not w.topics:  # the first chunk, with the channel records, is gone
            _summary_channels(w, data)
            if not w.topics:  # our writer registers the channels in TOPICS order
                w.topics = {i + 1: t for i, t in enumerate(TOPICS)}
        if nxt is None:
            break
        off = nxt
    _index_done(w, path)
    return w


def _what(w: _Walk, op: int, off: int) -> str:
    """What a damaged record was, as far as its opcode can be believed."""
    if w.data_end:
        return "summary"
    if op in (_OP_CHUNK, _OP_MESSAGE):
        return "chunk"
    if op == _OP_MESSAGE_INDEX:
        return "index"
    if op == _OP_ATTACHMENT:
        return "attachment"
    if op in (_OP_FOOTER, _OP_DATA_END) or op in (0x03, 0x08, 0x0A, 0x0B, 0x0D, 0x0E):
        return "summary"
    return "chunk"


def _attachment(w: _Walk, buf: memoryview, off: int, end: int) -> None:
    p = off + 9 + 16
    name, p = _str(buf, p)
    _media, p = _str(buf, p)
    (dlen,) = struct.unpack_from("<Q", buf, p)
    p += 8
    if p + dlen + 4 != end:
        raise _Corrupt(f"attachment at byte {off} does not fill its record")
    (crc,) = struct.unpack_from("<I", buf, end - 4)
    if crc != 0 and zlib.crc32(buf[off + 9 : end - 4]) != crc:
        w.damage(off, end, f"attachment {name!r} fails its CRC check", what="attachment")
        return
    if name == NET_ATTACHMENT and w.net_xml is None:
        w.net_xml = bytes(buf[p : p + dlen])


def _check_summary(w: _Walk, data: bytes, footer_at: int) -> None:
    foot = _footer(data)
    if foot is None:
        w.damage(footer_at, len(data), "malformed footer", what="summary")
        return
    at, start, crc = foot
    if start and crc != 0 and zlib.crc32(data[start : at + 25]) != crc:
        w.damage(start, len(data), "summary section fails its CRC check", what="summary")


def _index_done(w: _Walk, path: Path) -> None:
    """After a chunk's message indexes: every channel of the chunk must have had one."""
    del path
    if w._index is not None and w._index_left and w._index_left != set(w._index):
        a, b = w.chunk_at
        w.damage(b, b, f"message index of the chunk at byte {a} is missing", what="index")
    w._index = None
    w._index_left = set()


def _check_index(w: _Walk, buf: memoryview, off: int, end: int) -> None:
    """A message index record must list exactly the chunk's messages of its channel."""
    index = w._index
    if index is None:
        return
    cid, nbytes = struct.unpack_from("<HI", buf, off + 9)
    pairs = np.frombuffer(buf, dtype="<u8", count=(end - off - 15) // 8, offset=off + 15)
    want = index.get(cid)
    ok = (
        nbytes == end - off - 15
        and want is not None
        and cid in w._index_left
        and pairs.shape[0] == 2 * len(want)
        and np.array_equal(pairs, np.asarray(want, dtype=np.uint64).ravel())
    )
    w._index_left.discard(cid)
    if not ok:
        a, _ = w.chunk_at
        w.damage(off, end, f"message index of the chunk at byte {a} does not match it", "index")


def _chunk(w: _Walk, buf: memoryview, at: int, end: int, on_message: Visitor) -> None:
    body_start = at + 9
    t0, t1, usize, crc = _CHUNK.unpack_from(buf, body_start)
    del t0, t1  # chunks are chosen by byte range: a flipped time field costs nothing
    p = body_start + _CHUNK.size
    compression, p = _str(buf, p)
    (rlen,) = struct.unpack_from("<Q", buf, p)
    p += 8
    if p + rlen != end:
        raise _Corrupt(f"chunk at byte {at} does not fill its record")
    if usize > _MAX_CHUNK_BYTES:
        raise _Corrupt(f"chunk at byte {at} claims {usize} bytes")
    raw = buf[p : p + rlen]
    if compression == "zstd":
        try:
            if zstandard.frame_content_size(raw) not in (usize, -1):
                raise _Corrupt(f"chunk at byte {at} does not decompress to its size")
            data = zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
        except (zstandard.ZstdError, MemoryError) as exc:
            raise _Corrupt(f"chunk at byte {at} does not decompress: {exc}") from None
    elif compression == "lz4":
        try:
            import lz4.frame  # type: ignore[import-not-found]

            data = lz4.frame.decompress(bytes(raw))
        except Exception as exc:
            raise _Corrupt(f"chunk at byte {at} does not decompress: {exc}") from None
    elif compression == "":
        data = bytes(raw)
    else:
        raise _Corrupt(f"chunk at byte {at} uses unsupported compression {compression!r}")
    if len(data) != usize or (crc != 0 and zlib.crc32(data) != crc):
        raise _Corrupt(f"chunk at byte {at} fails its CRC check")
    cbuf = memoryview(data)
    off, size = 0, len(data)
    index: dict[int, list[tuple[int, int]]] | None = {} if w.verify else None
    w.chunk_at = (at, end)
    w._index = index
    topics, only = w.topics, w.only
    rec, msg, msg_size = _REC.unpack_from, _MSG.unpack_from, _MSG.size
    try:
        while off < size:
            op, length = rec(cbuf, off)
            s, e = off + 9, off + 9 + length
            if e > size:
                raise _Corrupt(f"record overruns the chunk at byte {at}")
            if op == _OP_MESSAGE:
                cid, seq, log_time, _pub = msg(cbuf, s)
                topic = topics.get(cid)
                if topic is None:
                    raise _Corrupt(f"message on unknown channel {cid} in the chunk at byte {at}")
                if index is not None:
                    index.setdefault(cid, []).append((log_time, off))
                if only is None or topic in only:
                    on_message(topic, log_time, seq, cbuf[s + msg_size : e])
            elif op == _OP_CHANNEL:
                _channel(w, cbuf[s:e])
            off = e
    except (struct.error, UnicodeDecodeError) as exc:
        raise _Corrupt(f"malformed record in the chunk at byte {at}: {exc}") from None
    w._index_left = set(index) if index is not None else set()


def _channel(w: _Walk, body: memoryview) -> None:
    cid, _schema = struct.unpack_from("<HH", body, 0)
    topic, _ = _str(body, 4)
    w.topics[cid] = topic


def _message(w: _Walk, body: memoryview, on_message: Visitor) -> None:
    cid, seq, log_time, _pub = _MSG.unpack_from(body, 0)
    w._index = None
    topic = w.topics.get(cid)
    if topic is None:
        raise _Corrupt(f"message on unknown channel {cid}")
    if w.only is None or topic in w.only:
        on_message(topic, log_time, seq, body[_MSG.size :])


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror}") from None


def _check_version(path: Path, version: str, what: str) -> None:
    try:
        major, _minor = parse_version(version)
    except ValueError:
        raise LogError(f"{path}: {what} has an unreadable schema version {version!r}") from None
    if major > SCHEMA_MAJOR:
        raise LogError(
            f"{path}: written with log schema {version}, newer than this reader's "
            f"{SCHEMA_VERSION}; upgrade pepcrl-tools to read it"
        )


# ---------------------------------------------------------------------------------------
# scanning a file: episodes, problems, channel statistics
# ---------------------------------------------------------------------------------------
def _captures(msgs: Iterable[Any]) -> tuple[Capture, ...]:
    return tuple(
        Capture(
            step=int(c.step), evader=int(c.evader), capturers=tuple(int(p) for p in c.capturers)
        )
        for c in msgs
    )


def scan_file(
    path: str | Path, *, collect: Callable[[EpisodeRef, _Parts], Any] | None = None
) -> FileInfo:
    """Scan one log file. Raises :class:`LogError` if it is not MCAP, not ours, or from a
    newer schema major. A file that merely ends early is not an error, and neither is a
    damaged chunk: the episodes with a message in it are dropped and named, with the byte
    range, in ``problems`` and ``damaged``; every other episode is kept.

    With ``collect``, the step messages of each episode are gathered in the same pass and
    ``collect(ref, parts)`` of every complete episode lands in ``FileInfo.collected``."""
    path = Path(path)
    step_cls = MESSAGES["Step"]
    last = [-1]
    data = _read_bytes(path)
    info = FileInfo(path=path, size=len(data))
    open_ep: dict[str, Any] = {}
    after: list[Damage] = []
    """The damage met since the last episode began (its messages may be orphans)."""
    versions: list[str] = []
    meta_cls, sum_cls, abort_cls = (
        MESSAGES["EpisodeMeta"],
        MESSAGES["EpisodeSummary"],
        MESSAGES["EpisodeAborted"],
    )
    w = _Walk(verify=True)

    def on_damage(d: Damage) -> None:
        if d.what != "chunk":
            return
        if open_ep:
            open_ep["damage"] = d
            d.episodes.append(int(open_ep["meta"].episode_id))
        after[:] = [d]

    def orphan(episode_id: int) -> None:
        """A message of an episode whose meta was in a damaged chunk."""
        if after and episode_id not in after[0].episodes:
            after[0].episodes.append(episode_id)

    def on_message(topic: str, log_time: int, _seq: int, body: memoryview) -> None:
        if log_time > last[0]:
            last[0] = log_time
        st = info.channels.get(topic)
        if st is None:
            st = info.channels[topic] = ChannelStats(topic=topic)
        st.messages += 1
        st.bytes += len(body)
        if topic == "/episode/step":
            info.step_frames += 1
            if open_ep:
                open_ep["frames"] += 1
                open_ep["bytes_end"] = w.chunk_at[1]
                if collect is not None and "damage" not in open_ep:
                    raw = bytes(body)
                    msg = step_cls.FromString(raw)
                    if msg.episode_id == open_ep["meta"].episode_id:
                        open_ep["parts"].steps.append(msg)
                        open_ep["parts"].bodies.append(raw)
            elif after:
                orphan(int(step_cls.FromString(bytes(body)).episode_id))
        elif topic == "/episode/meta":
            meta = meta_cls.FromString(bytes(body))
            _check_version(path, meta.schema_version, f"episode {meta.episode_id}")
            versions.append(meta.schema_version)
            if open_ep and "damage" not in open_ep:
                info.problems.append(
                    f"{path}: episode {open_ep['meta'].episode_id} dropped: "
                    f"no summary before episode {meta.episode_id} began"
                )
            open_ep.clear()
            after.clear()
            open_ep.update(
                meta=meta,
                frames=0,
                clock0=log_time // _NS,
                parts=_Parts(),
                bytes_start=w.chunk_at[0],
                bytes_end=w.chunk_at[1],
            )
        elif topic == "/episode/summary":
            summ = sum_cls.FromString(bytes(body))
            if not open_ep or open_ep["meta"].episode_id != summ.episode_id:
                if after:
                    orphan(int(summ.episode_id))
                else:
                    info.problems.append(
                        f"{path}: summary of episode {summ.episode_id} without meta"
                    )
                return
            if "damage" not in open_ep:
                open_ep["bytes_end"] = w.chunk_at[1]
                ref = _ref(path, open_ep, summ, log_time // _NS)
                info.episodes.append(ref)
                if collect is not None:
                    info.collected.append((ref, collect(ref, open_ep["parts"])))
            open_ep.clear()
        elif topic == "/episode/aborted":
            ab = abort_cls.FromString(bytes(body))
            if open_ep and open_ep["meta"].episode_id == ab.episode_id:
                m = open_ep["meta"]
                if "damage" not in open_ep:
                    info.problems.append(
                        f"{path}: partial episode {ab.episode_id} ({m.kind}, {m.algo}) dropped: "
                        f"{ab.reason} after {open_ep['frames']} frames"
                    )
                open_ep.clear()
            elif after:
                orphan(int(ab.episode_id))

    w.on_damage = on_damage
    try:
        _walk(path, data, on_message, w=w)
    except LogError:
        raise
    except Exception as exc:  # a protobuf payload that does not parse in a sound chunk
        raise LogError(f"{path}: corrupt log: {type(exc).__name__}: {exc}") from None
    info.damaged = w.damaged
    meta = w.metadata.get(METADATA_NAME)
    if meta is None:
        if w.cut_at is not None and w.cut_at <= 4096 and not info.channels:
            raise LogError(f"{path}: log file cut off before its header was complete")
        if not versions:
            raise LogError(
                f"{path}: an MCAP file, but not a pepcrl log (no {METADATA_NAME} metadata)"
            )
        # the file's metadata record is damaged: the episodes name their own version
        meta = {"schema_version": versions[0], "run_id": info.episodes[0].run_id
                if info.episodes else ""}  # fmt: skip
        if not any(d.what == "metadata" for d in w.damaged):
            w.damaged.append(
                Damage(start=8, end=8, reason=f"no {METADATA_NAME} metadata", what="metadata")
            )
    info.schema_version = meta.get("schema_version", "")
    _check_version(path, info.schema_version, "file")
    info.run_id = meta.get("run_id", "")
    info.has_net = w.net_xml is not None
    info.complete = w.complete
    info.cut_at = w.cut_at
    info.last_clock = last[0] // _NS if last[0] >= 0 else -1
    if open_ep and "damage" not in open_ep:
        m = open_ep["meta"]
        why = "the file ends before its summary" if not w.complete else "no summary"
        info.problems.append(
            f"{path}: partial episode {m.episode_id} ({m.kind}, {m.algo}) dropped: "
            f"{why}, {open_ep['frames']} of its frames on disk"
        )
    info.problems.extend(d.describe(path) for d in w.damaged)
    if not w.complete:
        cut = w.cut_at if w.cut_at is not None else info.size
        where = (
            f"ends after {info.size} bytes"
            if cut >= info.size
            else f"truncated at byte {cut} of {info.size}"
        )
        info.problems.append(
            f"{path}: {where} without a footer (the writer did not close it); "
            f"{len(info.episodes)} complete episodes recovered"
        )
    return info


def _counts(values: Any, n: int) -> np.ndarray:
    """int32 (n,) per-agent counts of a summary; zeros where the file predates them."""
    out = np.array(values, dtype=np.int32)
    return out if out.size == n else np.zeros(n, np.int32)


def _ref(path: Path, ep: dict[str, Any], summ: Any, clock_end: int) -> EpisodeRef:
    m = ep["meta"]
    return EpisodeRef(
        run_id=m.run_id,
        episode_id=int(m.episode_id),
        file=path,
        kind=m.kind,
        epoch=int(m.epoch),
        seed=int(m.seed),
        map_name=m.map_name,
        map_sha256=m.map_sha256,
        scenario=m.scenario,
        n_pursuers=int(m.n_pursuers),
        n_evaders=int(m.n_evaders),
        algo=m.algo,
        steps=int(summ.steps),
        success=bool(summ.success),
        reward_per_agent=np.array(summ.reward_per_agent, dtype=np.float32),
        captures=_captures(summ.captures),
        teleports=int(summ.teleports),
        agent_teleports=int(summ.agent_teleports),
        detail=m.detail,
        sim_config=json.loads(m.sim_config_json) if m.sim_config_json else {},
        extra=json.loads(m.extra_json) if m.extra_json else {},
        wall_time_s=float(summ.wall_time_s),
        pursuer_still_steps=_counts(summ.pursuer_still_steps, int(m.n_pursuers)),
        evader_still_steps=_counts(summ.evader_still_steps, int(m.n_evaders)),
        collisions=int(summ.collisions),
        agent_collisions=int(summ.agent_collisions),
        background_unjams=int(summ.background_unjams),
        sumo_warnings=int(summ.sumo_warnings),
        schema_version=m.schema_version,
        frames=int(ep["frames"]),
        clock_start=int(ep["clock0"]),
        clock_end=int(clock_end),
        byte_start=int(ep.get("bytes_start", 0)),
        byte_end=int(ep.get("bytes_end", 0)),
    )


# ---------------------------------------------------------------------------------------
# decoding frames
# ---------------------------------------------------------------------------------------
def _merged(cls: Any, bodies: list[bytes]) -> Any:
    """Parse the concatenation of serialized messages: protobuf merges them, appending
    every repeated field, so one packed array holds a field over all frames."""
    return cls.FromString(b"".join(bodies))


def _rows(ref: EpisodeRef, values: Any, dtype: Any, t1: int, width: int, name: str) -> np.ndarray:
    """A merged repeated field as (t1, width); a frame of another length is corrupt."""
    out = np.array(values, dtype=dtype)
    if out.shape[0] != t1 * width:
        raise LogError(
            f"{ref.file}: episode {ref.episode_id}: field {name} has {out.shape[0]} values "
            f"over {t1} frames, expected {width} per frame"
        )
    return out.reshape(t1, width)


@dataclass
class _Parts:
    """The messages of one episode, as the walk meets them."""

    steps: list[Any] = field(default_factory=list)
    bodies: list[bytes] = field(default_factory=list)
    background: dict[int, Any] = field(default_factory=dict)
    policy: dict[int, Any] = field(default_factory=dict)


class _EpisodeCollector:
    """Gathers the step (and background, policy) messages of the wanted episodes and
    builds each one as soon as the walk has passed it, so only one episode's messages
    are held at a time. Episodes are found by their clock window (unique in a run),
    not by id, so repeated episode ids in one file are told apart."""

    def __init__(
        self,
        refs: Iterable[EpisodeRef],
        build: Callable[[EpisodeRef, _Parts], Any],
        *,
        background: bool = True,
        policy: bool = True,
    ) -> None:
        self.refs = sorted(refs, key=lambda r: r.clock_start)
        self._starts = [r.clock_start for r in self.refs]
        self._build = build
        self.results: list[Any] = [None] * len(self.refs)
        self._done = [False] * len(self.refs)
        self.want_background = background
        self.want_policy = policy
        self._cur = -1
        self._parts = _Parts()
        self._step_cls = MESSAGES["Step"]
        self._bg_cls = MESSAGES["Background"]
        self._pol_cls = MESSAGES["PolicyOutput"]

    @property
    def topics(self) -> set[str]:
        out = {"/episode/step"}
        if self.want_background:
            out.add("/episode/background")
        if self.want_policy:
            out.add("/episode/policy")
        return out

    def _episode_at(self, clock: int) -> int | None:
        i = bisect.bisect_right(self._starts, clock) - 1
        if i >= 0 and clock <= self.refs[i].clock_end:
            return i
        return None

    def _finish(self) -> None:
        if self._cur >= 0 and not self._done[self._cur]:
            self.results[self._cur] = self._build(self.refs[self._cur], self._parts)
            self._done[self._cur] = True
        self._parts = _Parts()

    def finish(self) -> list[tuple[EpisodeRef, Any]]:
        """Build what is left (episodes without frames included); results by clock order."""
        self._finish()
        for i, ref in enumerate(self.refs):
            if not self._done[i]:
                self.results[i] = self._build(ref, _Parts())
                self._done[i] = True
        return list(zip(self.refs, self.results, strict=True))

    def __call__(self, topic: str, log_time: int, _seq: int, body: memoryview) -> None:
        i = self._episode_at(log_time // _NS)
        if i is None or self._done[i]:
            return
        if i != self._cur:
            self._finish()
            self._cur = i
        want = self.refs[i].episode_id
        parts = self._parts
        if topic == "/episode/step":
            raw = bytes(body)
            msg = self._step_cls.FromString(raw)
            if msg.episode_id == want:
                parts.steps.append(msg)
                parts.bodies.append(raw)
        elif topic == "/episode/background" and self.want_background:
            msg = self._bg_cls.FromString(bytes(body))
            if msg.episode_id == want:
                parts.background[msg.step] = msg
        elif topic == "/episode/policy" and self.want_policy:
            msg = self._pol_cls.FromString(bytes(body))
            if msg.episode_id == want:
                parts.policy[msg.step] = msg


def _build(ref: EpisodeRef, parts: _Parts) -> EpisodeData:
    steps, bodies, background, policy = parts.steps, parts.bodies, parts.background, parts.policy
    n, m = ref.n_pursuers, ref.n_evaders
    t1 = len(steps)
    n_lanes = len(steps[0].bv) if steps else 0
    merged = _merged(MESSAGES["Step"], bodies)
    p, e = merged.pursuers, merged.evaders

    def rows(values: Any, dtype: Any, width: int, name: str) -> np.ndarray:
        return _rows(ref, values, dtype, t1, width, name)

    data = EpisodeData(
        ref=ref,
        step=np.fromiter((s.step for s in steps), np.int32, count=t1),
        sim_time=np.fromiter((s.sim_time for s in steps), np.float64, count=t1),
        pursuer_lane=rows(p.lane, np.int32, n, "pursuers.lane"),
        pursuer_pos=rows(p.pos, np.float32, n, "pursuers.pos"),
        pursuer_xy=np.stack(
            [rows(p.x, np.float32, n, "pursuers.x"), rows(p.y, np.float32, n, "pursuers.y")], -1
        ),
        pursuer_speed=rows(p.speed, np.float32, n, "pursuers.speed"),
        pursuer_angle=rows(p.angle, np.float32, n, "pursuers.angle"),
        pursuer_action=rows(p.action, np.int8, n, "pursuers.action"),
        pursuer_reward=rows(p.reward, np.float32, n, "pursuers.reward"),
        pursuer_target=rows(p.target, np.int8, n, "pursuers.target"),
        pursuer_distance=rows(p.distance, np.float32, n, "pursuers.distance"),
        evader_lane=rows(e.lane, np.int32, m, "evaders.lane"),
        evader_pos=rows(e.pos, np.float32, m, "evaders.pos"),
        evader_xy=np.stack(
            [rows(e.x, np.float32, m, "evaders.x"), rows(e.y, np.float32, m, "evaders.y")], -1
        ),
        evader_speed=rows(e.speed, np.float32, m, "evaders.speed"),
        evader_angle=rows(e.angle, np.float32, m, "evaders.angle"),
        evader_captured=rows(e.captured, np.bool_, m, "evaders.captured"),
        bv=rows(merged.bv, np.int16, n_lanes, "bv"),
        captures=[_captures(s.captures) if len(s.captures) else () for s in steps],
        teleports=np.fromiter((s.teleports for s in steps), np.int32, count=t1),
        agent_teleports=np.fromiter((s.agent_teleports for s in steps), np.int32, count=t1),
        terminated=np.fromiter((s.terminated for s in steps), np.bool_, count=t1),
        truncated=np.fromiter((s.truncated for s in steps), np.bool_, count=t1),
    )
    if background:
        bgs: list[np.ndarray | None] = []
        for s in steps:
            b = background.get(s.step)
            if b is None:
                bgs.append(None)
            else:
                bgs.append(
                    np.stack(
                        [np.array(b.x, dtype=np.float32), np.array(b.y, dtype=np.float32)], -1
                    ).reshape(-1, 2)
                )
        data.background_xy = bgs
    if policy:
        pols = [policy.get(s.step) for s in steps]
        qa = next((p.q_columns for p in pols if p is not None and p.q_columns), 0)
        if qa:
            q = np.full((t1, n, qa), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.q_values) == n * qa:
                    q[i] = np.array(p.q_values, np.float32).reshape(n, qa)
            data.q_values = q
        if any(p is not None and p.attention_columns for p in pols):
            a = np.full((t1, n, m), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.attention) == n * m:
                    a[i] = np.array(p.attention, np.float32).reshape(n, m)
            data.attention = a
        d = next((len(p.feature) for p in pols if p is not None and len(p.feature)), 0)
        if d:
            f = np.full((t1, d), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.feature) == d:
                    f[i] = np.array(p.feature, np.float32)
            data.feature = f
        pa = next(
            (p.action_probs_columns for p in pols if p is not None and p.action_probs_columns), 0
        )
        if pa:
            pr = np.full((t1, n, pa), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.action_probs) == n * pa:
                    pr[i] = np.array(p.action_probs, np.float32).reshape(n, pa)
            data.action_probs = pr
        if any(p is not None and len(p.values) for p in pols):
            v = np.full((t1, n), np.nan, np.float32)
            for i, p in enumerate(pols):
                if p is not None and len(p.values) == n:
                    v[i] = np.array(p.values, np.float32)
            data.values = v
    return data


# ---------------------------------------------------------------------------------------
# runs
# ---------------------------------------------------------------------------------------
class Run:
    """A run folder or a single log file, opened by :func:`open_run`."""

    def __init__(
        self, path: Path, manifest: dict[str, Any], files: list[FileInfo], problems: list[str]
    ) -> None:
        self.path = path
        self.manifest = manifest
        self.files = files
        self.problems = problems
        self.episodes: list[EpisodeRef] = [e for f in files for e in f.episodes]
        """Complete episodes, in recording order."""

    @property
    def schema_version(self) -> str:
        for f in self.files:
            if f.schema_version:
                return f.schema_version
        return str(self.manifest.get("schema_version", ""))

    def network_xml(self) -> bytes:
        """The ``net.xml`` attached to the first file that carries one."""
        for f in self.files:
            if f.has_net:
                w = _walk(f.path, _read_bytes(f.path), lambda *a: None, stop_after_header=True)
                if w.net_xml is not None:
                    return w.net_xml
        raise LogError(f"{self.path}: no log file carries the road network (net.xml)")

    def _collect(
        self,
        refs: Iterable[EpisodeRef] | None,
        build: Callable[[EpisodeRef, _Parts], Any],
        *,
        background: bool,
        policy: bool,
    ) -> Iterator[tuple[EpisodeRef, Any]]:
        chosen = self.episodes if refs is None else list(refs)
        by_file: dict[Path, list[EpisodeRef]] = {}
        for r in chosen:
            by_file.setdefault(r.file, []).append(r)
        for path, rs in by_file.items():
            col = _EpisodeCollector(rs, build, background=background, policy=policy)
            window = None
            if all(r.byte_end for r in rs):
                window = (min(r.byte_start for r in rs), max(r.byte_end for r in rs))
            _walk(path, _read_bytes(path), col, byte_range=window, only=col.topics)
            built = {id(r): out for r, out in col.finish()}
            for r in rs:
                yield r, built[id(r)]

    def iter_episode_data(
        self,
        refs: Iterable[EpisodeRef] | None = None,
        *,
        background: bool = True,
        policy: bool = True,
    ) -> Iterator[EpisodeData]:
        """Frames of ``refs`` (default: every complete episode), one pass per file.
        ``background=False`` / ``policy=False`` skip decoding those channels."""
        for _r, data in self._collect(refs, _build, background=background, policy=policy):
            yield data

    def load_episode(self, ref: EpisodeRef | int) -> EpisodeData:
        """All frames of one complete episode (a ref, or an episode id of this run)."""
        if not isinstance(ref, EpisodeRef):
            found = [e for e in self.episodes if e.episode_id == int(ref)]
            if not found:
                raise LogError(f"{self.path}: no complete episode {ref}")
            ref = found[0]
        return next(self.iter_episode_data([ref]))

    def _learner(self, topic: str, make: Callable[[Path, int, Any], Any]) -> Iterator[Any]:
        cls_name = {
            "/learner/update": "LearnerUpdate",
            "/learner/pn": "PNUpdate",
            "/learner/checkpoint": "Checkpoint",
        }[topic]
        cls = MESSAGES[cls_name]
        for f in self.files:
            if f.channels.get(topic) is None:
                continue
            out: list[Any] = []

            def visit(
                t: str,
                log_time: int,
                _s: int,
                body: memoryview,
                _f: Path = f.path,
                _out: list[Any] = out,
            ) -> None:
                if t == topic:
                    _out.append(make(_f, log_time // _NS, cls.FromString(bytes(body))))

            _walk(f.path, _read_bytes(f.path), visit)
            yield from out

    def updates(self) -> Iterator[UpdateRecord]:
        """Every ``/learner/update`` record, in order."""
        return self._learner(
            "/learner/update",
            lambda p, c, m: UpdateRecord(
                file=p,
                clock=c,
                update=int(m.update),
                epoch=int(m.epoch),
                agent=int(m.agent),
                pn_scores=np.array(m.pn_scores, np.float32),
                sampling_probs=np.array(m.sampling_probs, np.float32),
                chosen_ids=np.array(m.chosen_ids, np.int64),
                beta=float(m.beta),
                is_weights=np.array(m.is_weights, np.float32),
                dqn_loss=float(m.dqn_loss),
                epsilon=float(m.epsilon),
                target_loss=float(m.target_loss),
                actor_loss=float(m.actor_loss),
                entropy=float(m.entropy),
                losses=dict(zip(m.loss_names, (float(x) for x in m.loss_values), strict=False)),
            ),
        )

    def pn_updates(self) -> Iterator[PNUpdateRecord]:
        """Every ``/learner/pn`` record, in order."""
        return self._learner(
            "/learner/pn",
            lambda p, c, m: PNUpdateRecord(
                file=p,
                clock=c,
                update=int(m.update),
                epoch=int(m.epoch),
                delta_r=np.array(m.delta_r, np.float32),
                pn_loss=float(m.pn_loss),
            ),
        )

    def checkpoints(self) -> Iterator[CheckpointRecord]:
        """Every ``/learner/checkpoint`` record, in order."""
        return self._learner(
            "/learner/checkpoint",
            lambda p, c, m: CheckpointRecord(
                file=p,
                clock=c,
                epoch=int(m.epoch),
                agent=int(m.agent),
                sha256=m.sha256,
                path=m.path,
            ),
        )


_MANIFEST_TYPES: dict[str, tuple[type, ...]] = {
    "algo": (str,), "run_id": (str,), "map_name": (str,), "map_sha256": (str,),
    "scenario": (str,), "kind": (str,), "schema_version": (str,), "format": (str,),
    "net_file": (str,), "seed": (int,), "n_pursuers": (int,), "n_evaders": (int,),
    "n_background": (int,), "epochs": (int,), "episodes": (int,), "workers": (int,),
    "sim_config": (dict,), "train_config": (dict,), "dqn_config": (dict,),
    "pn_config": (dict,), "cognition_config": (dict,), "offline_config": (dict,),
}  # fmt: skip
"""The manifest fields that code reads, and their JSON types (null is allowed)."""


def read_manifest(path: str | Path) -> tuple[dict[str, Any], list[str]]:
    """A run's ``manifest.json`` as a dict, and what is wrong with it: unreadable, not a
    JSON object, or a known field of the wrong type (such fields are left out, so the
    rest can still be used). Never raises for a bad manifest."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return {}, [f"{path}: unreadable manifest: {exc}"]
    if not isinstance(raw, dict):
        return {}, [f"{path}: the manifest is a JSON {type(raw).__name__}, not an object"]
    problems = []
    out: dict[str, Any] = {}
    for key, value in raw.items():
        want = _MANIFEST_TYPES.get(key)
        bad = (
            want is not None
            and value is not None
            and (not isinstance(value, want) or (isinstance(value, bool) and bool not in want))
        )
        if bad and want is not None:
            names = {str: "a string", int: "an integer", dict: "an object"}
            problems.append(
                f"{path}: field {key!r} is {type(value).__name__} {json.dumps(value)[:40]}, "
                f"expected {names.get(want[0], want[0].__name__)}"
            )
            continue
        out[key] = value
    return out, problems


def open_run(
    path: str | Path, *, collect: Callable[[EpisodeRef, _Parts], Any] | None = None
) -> Run:
    """Open a run folder or one ``.mcap`` file. See the module docstring for errors.
    ``collect`` is passed to :func:`scan_file` for every file."""
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such file or folder")
    if path.is_file():
        info = scan_file(path, collect=collect)
        manifest: dict[str, Any] = {}
        side = path.parent / "manifest.json"
        if side.is_file():
            manifest, _ignored = read_manifest(side)
        return Run(path, manifest, [info], list(info.problems))
    problems: list[str] = []
    manifest = {}
    mpath = path / "manifest.json"
    files = sorted(path.glob("*.mcap"))
    if mpath.is_file():
        manifest, bad = read_manifest(mpath)
        problems.extend(bad)
        if "schema_version" in manifest:
            try:
                parse_version(str(manifest["schema_version"]))
            except ValueError:
                problems.append(
                    f"{mpath}: unreadable schema version {manifest['schema_version']!r}"
                )
            else:  # a newer major refuses the run
                _check_version(mpath, str(manifest["schema_version"]), "manifest")
    elif not files:
        raise LogError(f"{path}: not a run folder (no manifest.json and no .mcap files)")
    else:
        problems.append(f"{path}: no manifest.json")
    infos: list[FileInfo] = []
    for f in files:
        try:
            info = scan_file(f, collect=collect)
        except LogError as exc:
            problems.append(str(exc))
            continue
        infos.append(info)
        problems.extend(info.problems)
    return Run(path, manifest, infos, problems)


# ---------------------------------------------------------------------------------------
# Polars frames
# ---------------------------------------------------------------------------------------
def _expand(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    items = [paths] if isinstance(paths, (str, Path)) else list(paths)
    out: list[Path] = []
    for p in map(Path, items):
        if p.is_dir() and not (p / "manifest.json").exists() and not any(p.glob("*.mcap")):
            subs = sorted(d for d in p.iterdir() if d.is_dir() and (d / "manifest.json").exists())
            if subs:
                out.extend(subs)
                continue
        out.append(p)
    return out


EPISODE_SCHEMA = {
    "run_id": pl.String,
    "file": pl.String,
    "episode_id": pl.Int64,
    "kind": pl.String,
    "epoch": pl.Int64,
    "seed": pl.Int64,
    "map_name": pl.String,
    "scenario": pl.String,
    "n_pursuers": pl.Int64,
    "n_evaders": pl.Int64,
    "algo": pl.String,
    "steps": pl.Int64,
    "success": pl.Boolean,
    "reward_mean": pl.Float64,
    "teleports": pl.Int64,
    "agent_teleports": pl.Int64,
    "pursuer_still_steps": pl.Int64,
    "collisions": pl.Int64,
    "background_unjams": pl.Int64,
}


def episodes_frame(paths: str | Path | Iterable[str | Path]) -> pl.LazyFrame:
    """One row per complete episode over runs/files. ``reward_mean`` is the per-step
    reward averaged over pursuers: sum over steps and pursuers / (steps * N)."""
    rows: dict[str, list[Any]] = {k: [] for k in EPISODE_SCHEMA}
    for p in _expand(paths):
        for e in open_run(p).episodes:
            denom = e.steps * e.n_pursuers
            rows["run_id"].append(e.run_id)
            rows["file"].append(str(e.file))
            rows["episode_id"].append(e.episode_id)
            rows["kind"].append(e.kind)
            rows["epoch"].append(e.epoch)
            rows["seed"].append(e.seed)
            rows["map_name"].append(e.map_name)
            rows["scenario"].append(e.scenario)
            rows["n_pursuers"].append(e.n_pursuers)
            rows["n_evaders"].append(e.n_evaders)
            rows["algo"].append(e.algo)
            rows["steps"].append(e.steps)
            rows["success"].append(e.success)
            rows["reward_mean"].append(
                float(np.sum(e.reward_per_agent, dtype=np.float64)) / denom if denom else None
            )
            rows["teleports"].append(e.teleports)
            rows["agent_teleports"].append(e.agent_teleports)
            rows["pursuer_still_steps"].append(int(e.pursuer_still_steps.sum()))
            rows["collisions"].append(e.collisions)
            rows["background_unjams"].append(e.background_unjams)
    return pl.DataFrame(rows, schema=EPISODE_SCHEMA).lazy()


STEP_SCHEMA = {
    "run_id": pl.String,
    "episode_id": pl.Int64,
    "kind": pl.String,
    "algo": pl.String,
    "step": pl.Int32,
    "agent": pl.Int32,
    "lane": pl.Int32,
    "pos": pl.Float32,
    "x": pl.Float32,
    "y": pl.Float32,
    "speed": pl.Float32,
    "action": pl.Int8,
    "reward": pl.Float32,
    "target": pl.Int8,
    "distance": pl.Float32,
}


def _steps_table(ref: EpisodeRef, parts: _Parts) -> pl.DataFrame:
    steps, bodies = parts.steps, parts.bodies
    n, t1 = ref.n_pursuers, len(steps)
    rows = t1 * n
    p = _merged(MESSAGES["Step"], bodies).pursuers

    def col(name: str, dtype: Any) -> np.ndarray:
        return _rows(ref, getattr(p, name), dtype, t1, n, f"pursuers.{name}").ravel()

    def const(value: str) -> pl.Series:
        return pl.Series([value], dtype=pl.String).new_from_index(0, rows)

    return pl.DataFrame(
        {
            "run_id": const(ref.run_id),
            "episode_id": np.full(rows, ref.episode_id, np.int64),
            "kind": const(ref.kind),
            "algo": const(ref.algo),
            "step": np.repeat(np.fromiter((s.step for s in steps), np.int32, count=t1), n),
            "agent": np.tile(np.arange(n, dtype=np.int32), t1),
            "lane": col("lane", np.int32),
            "pos": col("pos", np.float32),
            "x": col("x", np.float32),
            "y": col("y", np.float32),
            "speed": col("speed", np.float32),
            "action": col("action", np.int8),
            "reward": col("reward", np.float32),
            "target": col("target", np.int8),
            "distance": col("distance", np.float32),
        },
        schema=STEP_SCHEMA,
    )


def steps_frame(paths: str | Path | Iterable[str | Path]) -> pl.LazyFrame:
    """Long table, one row per (complete episode, frame, pursuer) over runs/files, read in
    one pass per file."""
    parts = [
        table
        for p in _expand(paths)
        for f in open_run(p, collect=_steps_table).files
        for _r, table in f.collected
    ]
    if not parts:
        return pl.DataFrame(schema=STEP_SCHEMA).lazy()
    return pl.concat(parts, how="vertical").lazy()


__all__ = [
    "ChannelStats",
    "Damage",
    "CheckpointRecord",
    "EpisodeData",
    "EpisodeRef",
    "FileInfo",
    "PNUpdateRecord",
    "Run",
    "UpdateRecord",
    "episodes_frame",
    "open_run",
    "read_manifest",
    "scan_file",
    "steps_frame",
]
