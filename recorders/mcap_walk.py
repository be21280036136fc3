"""The MCAP record walker behind the reader: top-level records, chunks, damage.

It reads MCAP records itself rather than through ``mcap.reader``, so it can tell a file
that merely ends early (a crash: every record before the cut is kept) from one that is
damaged, and recover from damage one chunk at a time. A chunk that fails its CRC or
decompression, or a record that does not parse, is skipped up to the next chunk found
after it; :class:`Damage` names the byte range (the scan names the episodes it cost).
Damage that costs no message is reported too: a message index that does not match its
chunk, an attachment (the map) or a summary section that fails its CRC. Knows MCAP's
framing and the pepcrl file's metadata and attachment names, not its messages.

Kept by the figure (``pepcrl-tools bench record --episodes 20 --codec``, medians of 3
rounds on a 20-episode log): a whole-file walk with CRCs reads 192,945 messages/s against
40,985 for ``mcap``'s ``iter_messages`` (4.7x), and 4 flipped bytes at 25 % of the file
cost one episode here (19 of 20 recovered) against 16 for mcap's streaming reader (4
recovered) and all 20 for its seeking reader.
"""

from __future__ import annotations

import contextlib
import struct
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zstandard

from recorders.errors import LogError
from recorders.schema import (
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
                    else:
                        _chunk_frame(buf, off, end)  # skipped, but it must fill its record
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


def _chunk_frame(buf: memoryview, at: int, end: int) -> tuple[int, int, str, int, int]:
    """(uncompressed size, CRC, compression, records offset, records length) of the chunk
    record at ``at``; raises :class:`_Corrupt` unless its records fill it to ``end``.

    Checked for every chunk, the ones a byte range skips undecompressed too: a flipped
    length field would otherwise send the walk into the middle of the chunks after it,
    and the resync from there could pass over an intact episode's chunks that the scan
    (which decompresses every chunk) reports as readable."""
    body_start = at + 9
    t0, t1, usize, crc = _CHUNK.unpack_from(buf, body_start)
    del t0, t1  # chunks are chosen by byte range: a flipped time field costs nothing
    p = body_start + _CHUNK.size
    compression, p = _str(buf, p)
    (rlen,) = struct.unpack_from("<Q", buf, p)
    p += 8
    if p + rlen != end:
        raise _Corrupt(f"chunk at byte {at} does not fill its record")
    return usize, crc, compression, p, rlen


def _chunk(w: _Walk, buf: memoryview, at: int, end: int, on_message: Visitor) -> None:
    usize, crc, compression, p, rlen = _chunk_frame(buf, at, end)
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
