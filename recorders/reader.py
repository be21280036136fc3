"""Read pursuit logs back: the one loader that knows the schema.

``open_run(path)`` takes a run folder (``manifest.json`` + ``*.mcap``) or one ``.mcap``
file. It lists the *complete* episodes (meta and summary both on disk) and says in
``problems`` what it dropped: partial episodes (named), files cut short, corrupt files.

The file walker here reads MCAP records itself rather than through ``mcap.reader``, so
it can tell a file that merely ends early (a crash: every record before the cut is
kept) from one that is damaged (a chunk CRC or decompression failure, bad magic, a
record that does not parse). Opened alone, a damaged file, a file from a newer schema
major, or a file that is not MCAP raises a one-line :class:`LogError` naming it; in a
run folder the file goes into ``problems`` and the other files' episodes are kept.
"""

from __future__ import annotations

import bisect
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
    parse_version,
)

MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x04, 0x05, 0x06
_OP_ATTACHMENT, _OP_METADATA, _OP_DATA_END = 0x09, 0x0C, 0x0F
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
    schema_version: str = SCHEMA_VERSION
    frames: int = 0
    """Frames recorded (step 0 included)."""
    clock_start: int = 0
    """Run step clock of its first record (log_time / 1e9)."""
    clock_end: int = 0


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


# ---------------------------------------------------------------------------------------
# the record walker
# ---------------------------------------------------------------------------------------
class _Corrupt(Exception):
    pass


def _str(buf: bytes | memoryview, off: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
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
class _Walk:
    """Everything outside messages that a walk collects."""

    topics: dict[int, str] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    net_xml: bytes | None = None
    complete: bool = False
    cut_at: int | None = None
    only: frozenset[str] | None = None
    """Topics whose messages are delivered (None: all)."""


def _walk(
    path: Path,
    data: bytes,
    on_message: Visitor,
    *,
    clock_range: tuple[int, int] | None = None,
    stop_after_header: bool = False,
    only: Iterable[str] | None = None,
) -> _Walk:
    """Walk the top-level records of an MCAP file held in ``data``.

    Messages go to ``on_message``; chunks outside ``clock_range`` (inclusive, in run
    clock units) are skipped undecompressed. A record that runs past the end of the data
    sets ``cut_at``; anything malformed raises :class:`_Corrupt`. ``only`` limits the
    messages delivered to those topics.
    """
    w = _Walk(only=None if only is None else frozenset(only))
    if data[:8] != MAGIC:
        raise LogError(f"{path}: not an MCAP file (bad magic)")
    buf = memoryview(data)
    size = len(data)
    off = 8
    # A file that ends with the closing magic was finished: a record running past its
    # end is damage, not a crash.
    closed = size >= 16 and data[-8:] == MAGIC
    lo = hi = 0
    if clock_range is not None:
        lo, hi = clock_range[0] * _NS, clock_range[1] * _NS
    try:
        while True:
            if off + 9 > size:
                w.cut_at = off
                break
            op, length = _REC.unpack_from(buf, off)
            body_start = off + 9
            end = body_start + length
            if end > size:
                if closed:
                    raise _Corrupt(f"record at byte {off} runs past the end of a closed file")
                w.cut_at = off
                break
            if not 0x01 <= op <= 0x0F:
                raise _Corrupt(f"unknown record opcode {op:#x} at byte {off}")
            if op == _OP_CHUNK:
                if stop_after_header:
                    break
                t0, t1, usize, crc = _CHUNK.unpack_from(buf, body_start)
                p = body_start + _CHUNK.size
                compression, p = _str(buf, p)
                (rlen,) = struct.unpack_from("<Q", buf, p)
                p += 8
                if p + rlen > end:
                    raise _Corrupt(f"chunk at byte {off} overruns its record")
                # the first chunk also holds the channel records: never skip it
                if clock_range is None or not w.topics or not (t1 < lo or t0 > hi):
                    _chunk(w, buf[p : p + rlen], compression, usize, crc, off, on_message)
            elif op == _OP_CHANNEL:
                _channel(w, buf[body_start:end])
            elif op == _OP_MESSAGE:
                _message(w, buf[body_start:end], on_message)
            elif op == _OP_METADATA:
                name, p = _str(buf, body_start)
                w.metadata[name], _ = _map(buf, p)
            elif op == _OP_ATTACHMENT:
                p = body_start + 16
                name, p = _str(buf, p)
                _media, p = _str(buf, p)
                (dlen,) = struct.unpack_from("<Q", buf, p)
                p += 8
                if name == NET_ATTACHMENT and w.net_xml is None:
                    w.net_xml = bytes(buf[p : p + dlen])
                if stop_after_header and w.net_xml is not None:
                    break
            elif op == _OP_FOOTER:
                w.complete = True
                if bytes(buf[end : end + 8]) != MAGIC:
                    raise _Corrupt("footer is not followed by the closing magic")
                break
            off = end
    except (struct.error, UnicodeDecodeError, IndexError) as exc:
        raise _Corrupt(f"malformed record at byte {off}: {exc}") from None
    return w


def _chunk(
    w: _Walk,
    raw: memoryview,
    compression: str,
    usize: int,
    crc: int,
    at: int,
    on_message: Visitor,
) -> None:
    if compression == "zstd":
        try:
            data = zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
        except zstandard.ZstdError as exc:
            raise _Corrupt(f"chunk at byte {at} does not decompress: {exc}") from None
    elif compression == "":
        data = bytes(raw)
    else:
        raise _Corrupt(f"chunk at byte {at} uses unsupported compression {compression!r}")
    if len(data) != usize or (crc != 0 and zlib.crc32(data) != crc):
        raise _Corrupt(f"chunk at byte {at} fails its CRC check")
    buf = memoryview(data)
    off, size = 0, len(data)
    topics, only = w.topics, w.only
    rec, msg, msg_size = _REC.unpack_from, _MSG.unpack_from, _MSG.size
    while off < size:
        op, length = rec(buf, off)
        s, e = off + 9, off + 9 + length
        if e > size:
            raise _Corrupt(f"record overruns the chunk at byte {at}")
        if op == _OP_MESSAGE:
            cid, seq, log_time, _pub = msg(buf, s)
            topic = topics.get(cid)
            if topic is None:
                raise _Corrupt(f"message on unknown channel {cid}")
            if only is None or topic in only:
                on_message(topic, log_time, seq, buf[s + msg_size : e])
        elif op == _OP_CHANNEL:
            _channel(w, buf[s:e])
        off = e


def _channel(w: _Walk, body: memoryview) -> None:
    cid, _schema = struct.unpack_from("<HH", body, 0)
    topic, _ = _str(body, 4)
    w.topics[cid] = topic


def _message(w: _Walk, body: memoryview, on_message: Visitor) -> None:
    cid, seq, log_time, _pub = _MSG.unpack_from(body, 0)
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
    """Scan one log file. Raises :class:`LogError` if it is not MCAP, not ours, damaged,
    or from a newer schema major; a file that merely ends early is not an error.

    With ``collect``, the step messages of each episode are gathered in the same pass and
    ``collect(ref, parts)`` of every complete episode lands in ``FileInfo.collected``."""
    path = Path(path)
    step_cls = MESSAGES["Step"]
    last = [-1]
    data = _read_bytes(path)
    info = FileInfo(path=path, size=len(data))
    open_ep: dict[str, Any] = {}
    meta_cls, sum_cls, abort_cls = (
        MESSAGES["EpisodeMeta"],
        MESSAGES["EpisodeSummary"],
        MESSAGES["EpisodeAborted"],
    )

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
                if collect is not None:
                    raw = bytes(body)
                    msg = step_cls.FromString(raw)
                    if msg.episode_id == open_ep["meta"].episode_id:
                        open_ep["parts"].steps.append(msg)
                        open_ep["parts"].bodies.append(raw)
        elif topic == "/episode/meta":
            meta = meta_cls.FromString(bytes(body))
            _check_version(path, meta.schema_version, f"episode {meta.episode_id}")
            if open_ep:
                info.problems.append(
                    f"{path}: episode {open_ep['meta'].episode_id} dropped: "
                    f"no summary before episode {meta.episode_id} began"
                )
            open_ep.clear()
            open_ep.update(meta=meta, frames=0, clock0=log_time // _NS, parts=_Parts())
        elif topic == "/episode/summary":
            summ = sum_cls.FromString(bytes(body))
            if not open_ep or open_ep["meta"].episode_id != summ.episode_id:
                info.problems.append(f"{path}: summary of episode {summ.episode_id} without meta")
                return
            ref = _ref(path, open_ep, summ, log_time // _NS)
            info.episodes.append(ref)
            if collect is not None:
                info.collected.append((ref, collect(ref, open_ep["parts"])))
            open_ep.clear()
        elif topic == "/episode/aborted":
            ab = abort_cls.FromString(bytes(body))
            if open_ep and open_ep["meta"].episode_id == ab.episode_id:
                m = open_ep["meta"]
                info.problems.append(
                    f"{path}: partial episode {ab.episode_id} ({m.kind}, {m.algo}) dropped: "
                    f"{ab.reason} after {open_ep['frames']} frames"
                )
                open_ep.clear()

    try:
        w = _walk(path, data, on_message)
    except _Corrupt as exc:
        raise LogError(f"{path}: corrupt MCAP file: {exc}") from None
    except Exception as exc:  # a protobuf payload that does not parse, for one
        if isinstance(exc, LogError):
            raise
        raise LogError(f"{path}: corrupt log: {type(exc).__name__}: {exc}") from None
    meta = w.metadata.get(METADATA_NAME)
    if meta is None:
        if w.cut_at is not None and w.cut_at <= 4096 and not info.channels:
            raise LogError(f"{path}: log file cut off before its header was complete")
        raise LogError(f"{path}: an MCAP file, but not a pepcrl log (no {METADATA_NAME} metadata)")
    info.schema_version = meta.get("schema_version", "")
    _check_version(path, info.schema_version, "file")
    info.run_id = meta.get("run_id", "")
    info.has_net = w.net_xml is not None
    info.complete = w.complete
    info.cut_at = w.cut_at
    info.last_clock = last[0] // _NS if last[0] >= 0 else -1
    if open_ep:
        m = open_ep["meta"]
        why = "the file ends before its summary" if not w.complete else "no summary"
        info.problems.append(
            f"{path}: partial episode {m.episode_id} ({m.kind}, {m.algo}) dropped: "
            f"{why}, {open_ep['frames']} of its frames on disk"
        )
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
        schema_version=m.schema_version,
        frames=int(ep["frames"]),
        clock_start=int(ep["clock0"]),
        clock_end=int(clock_end),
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
            lo = min(r.clock_start for r in rs)
            hi = max(r.clock_end for r in rs)
            try:
                _walk(path, _read_bytes(path), col, clock_range=(lo, hi), only=col.topics)
            except _Corrupt as exc:
                raise LogError(f"{path}: corrupt MCAP file: {exc}") from None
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

            try:
                _walk(f.path, _read_bytes(f.path), visit)
            except _Corrupt as exc:
                raise LogError(f"{f.path}: corrupt MCAP file: {exc}") from None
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
            try:
                manifest = json.loads(side.read_text())
            except (OSError, ValueError):
                manifest = {}
        return Run(path, manifest, [info], list(info.problems))
    problems: list[str] = []
    manifest = {}
    mpath = path / "manifest.json"
    files = sorted(path.glob("*.mcap"))
    if mpath.is_file():
        try:
            manifest = json.loads(mpath.read_text())
        except (OSError, ValueError) as exc:
            problems.append(f"{mpath}: unreadable manifest: {exc}")
        if "schema_version" in manifest:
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
    "CheckpointRecord",
    "EpisodeData",
    "EpisodeRef",
    "FileInfo",
    "PNUpdateRecord",
    "Run",
    "UpdateRecord",
    "episodes_frame",
    "open_run",
    "scan_file",
    "steps_frame",
]
