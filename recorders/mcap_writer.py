"""A lean MCAP writer: the subset of ``mcap.writer.Writer`` the log uses, faster per message.

Kept by the figure (issue 16): ``pepcrl-tools bench record --codec`` writes one log's
messages again with both writers, same calls, same bytes; this one took 11.6 us per
message against the package's 17.5 (0.66x, median of 3 rounds, 3 grid3x3 P6-E3 greedy
episodes, 2,486 messages, load average ~9 on 2 cores). At two messages per step that is
about 12 us of a ~2 ms step, a fifth of the 3 % recording budget. Where that stops
paying (a faster ``mcap`` writer), use the package: the bytes are the same.

It writes exactly the bytes ``mcap.writer.Writer`` writes with its defaults (zstd chunks,
every index, repeated schemas and channels, statistics, summary offsets, record CRCs,
no data-section CRC) for the same calls; a test holds it to that. Why: the reference
writer spends about 8 us of Python per message; this one keeps a chunk as a list of
byte strings and packs each message header with one ``struct`` call.
"""

from __future__ import annotations

import contextlib
import os
import struct
import zlib
from concurrent.futures import Future, ThreadPoolExecutor
from typing import IO, Any

import numpy as np
import zstandard

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 7, 8, 9, 10
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 11, 12, 13, 14, 15

_MSG = struct.Struct("<BQHIQQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")


def _s(text: str) -> bytes:
    raw = text.encode()
    return _U32.pack(len(raw)) + raw


def _map(items: dict[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in items.items())
    return _U32.pack(len(body)) + body


def _settle(futures: list[Future[None]]) -> None:
    """Wait for each future in turn, dropping it from the list once done (raising what
    it raised, once)."""
    while futures:
        first = futures[0]
        try:
            first.result()
        finally:
            if first.done():
                futures.pop(0)


def fsync(fileno: int) -> None:
    """``os.fsync``, where the file can be synced (not a pipe, say)."""
    with contextlib.suppress(OSError):
        os.fsync(fileno)


def _pairs(entries: list[tuple[int, int] | np.ndarray]) -> bytes:
    """A chunk's (log time, offset) index entries of one channel as little-endian u64s."""
    if not any(isinstance(e, np.ndarray) for e in entries):
        return np.array(entries, "<u8").tobytes()
    runs: list[np.ndarray] = []
    loose: list[tuple[int, int]] = []
    for e in entries:
        if isinstance(e, np.ndarray):
            if loose:
                runs.append(np.array(loose, "<u8"))
                loose = []
            runs.append(e.astype("<u8", copy=False))
        else:
            loose.append(e)
    if loose:
        runs.append(np.array(loose, "<u8"))
    return np.concatenate(runs).tobytes()


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


class McapWriter:
    """Writes an MCAP file to ``stream`` (not closed by :meth:`finish`)."""

    def __init__(
        self, stream: IO[bytes], *, chunk_size: int = 1024 * 1024, background: bool = False
    ) -> None:
        self._out = stream
        self._chunk_size = chunk_size
        self._background = background
        self._pool: ThreadPoolExecutor | None = None
        self._writes: list[Future[None]] = []
        """Chunks handed to the pool, in order, not yet seen written."""
        self._syncs: list[Future[None]] = []
        self._thread_failed = False
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._attachment_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0
        self._n_attachments = self._n_metadata = self._n_chunks = 0
        self._reset_chunk()

    def _reset_chunk(self) -> None:
        self._parts: list[bytes | bytearray] = []
        self._size = 0
        self._indexes: dict[int, list[tuple[int, int] | np.ndarray]] = {}
        """Per channel, its messages' (log time, offset) in the chunk: a pair per message
        ``add_message`` wrote, a (k, 2) array per run ``add_records`` wrote."""
        self._n_messages = 0
        self._t0 = 0
        self._t1 = 0

    def _chunk_add(self, record: bytes) -> None:
        self._parts.append(record)
        self._size += len(record)

    # -- the API of mcap.writer.Writer that the log uses ----------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        self.wait()
        self._out.write(MAGIC + _record(OP_HEADER, _s(profile) + _s(library)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self.wait()
        offset = self._out.tell()
        record = _record(OP_METADATA, _s(name) + _map(data))
        self._out.write(record)
        self._n_metadata += 1
        self._metadata_indexes.append(
            _record(OP_METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(record)) + _s(name))
        )

    def add_attachment(
        self, create_time: int, log_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        self.wait()
        offset = self._out.tell()
        body = (
            _U64.pack(log_time)
            + _U64.pack(create_time)
            + _s(name)
            + _s(media_type)
            + _U64.pack(len(data))
            + data
        )
        record = _record(OP_ATTACHMENT, body + _U32.pack(zlib.crc32(body)))
        self._out.write(record)
        self._n_attachments += 1
        self._attachment_indexes.append(
            _record(
                OP_ATTACHMENT_INDEX,
                _U64.pack(offset)
                + _U64.pack(len(record))
                + _U64.pack(log_time)
                + _U64.pack(create_time)
                + _U64.pack(len(data))
                + _s(name)
                + _s(media_type),
            )
        )

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        record = _record(
            OP_SCHEMA, _U16.pack(schema_id) + _s(name) + _s(encoding) + _U32.pack(len(data)) + data
        )
        self._schemas.append(record)
        self._chunk_add(record)
        self._maybe_finalize()
        return schema_id

    def register_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str] | None = None,
    ) -> int:
        channel_id = len(self._channels) + 1
        record = _record(
            OP_CHANNEL,
            _U16.pack(channel_id)
            + _U16.pack(schema_id)
            + _s(topic)
            + _s(message_encoding)
            + _map(metadata or {}),
        )
        self._channels.append(record)
        self._chunk_add(record)
        self._maybe_finalize()
        return channel_id

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        if self._message_count == 0:
            self._start_time = log_time
        elif log_time < self._start_time:
            self._start_time = log_time
        if log_time > self._end_time:
            self._end_time = log_time
        self._counts[channel_id] = self._counts.get(channel_id, 0) + 1
        self._message_count += 1
        if self._n_messages == 0:
            self._t0 = self._t1 = log_time
        else:
            if log_time < self._t0:
                self._t0 = log_time
            if log_time > self._t1:
                self._t1 = log_time
        index = self._indexes.get(channel_id)
        if index is None:
            index = self._indexes[channel_id] = []
        index.append((log_time, self._size))
        self._n_messages += 1
        head = _MSG.pack(OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time)
        self._parts.append(head)
        self._parts.append(data)
        self._size += len(head) + len(data)
        if self._size > self._chunk_size:
            self._finalize(wait=False)

    def room(self) -> int:
        """Bytes the chunk in progress takes before it closes (after the message that
        passes them)."""
        return self._chunk_size - self._size

    def add_records(self, data: bytes | bytearray, rows: np.ndarray) -> None:
        """Message records already framed (``recorders.stepcodec``), end to end, as
        ``add_message`` would have written them one by one: ``rows`` holds each one's
        (channel, log time, offset in ``data``), in order. The books are kept as
        ``add_message`` keeps them, and the chunk closes if it is now full (the caller
        stops the records after the message that fills it)."""
        n = len(rows)
        if not n:
            return
        channels, times = rows[:, 0], rows[:, 1]
        t_min, t_max = int(times.min()), int(times.max())
        if self._message_count == 0 or t_min < self._start_time:
            self._start_time = t_min
        self._end_time = max(self._end_time, t_max)
        if self._n_messages == 0:
            self._t0, self._t1 = t_min, t_max
        else:
            self._t0, self._t1 = min(self._t0, t_min), max(self._t1, t_max)
        ids, first = np.unique(channels, return_index=True)
        for channel_id in ids[np.argsort(first)].tolist():  # (first seen, first in the books)
            mask = channels == channel_id
            self._counts[channel_id] = self._counts.get(channel_id, 0) + int(mask.sum())
            index = self._indexes.get(channel_id)
            if index is None:
                index = self._indexes[channel_id] = []
            index.append(np.stack([times[mask], rows[mask, 2] + np.uint64(self._size)], axis=1))
        self._message_count += n
        self._n_messages += n
        self._parts.append(data)
        self._size += len(data)
        if self._size > self._chunk_size:
            self._finalize(wait=False)

    def flush(self) -> None:
        """Close the chunk in progress (if it holds a message), wait for the chunks still
        being written, and flush the stream: every record added so far is in it."""
        self._finalize()
        self._out.flush()

    def wait(self) -> None:
        """Wait for the chunks handed to the writer's thread (raising what writing one
        raised); the stream is then this thread's again. A chunk is forgotten only once
        it is done: interrupted here (Ctrl-C), the next wait waits for it again."""
        _settle(self._writes)

    def sync_later(self, fileno: int) -> None:
        """``os.fsync(fileno)`` on the writer's thread (at once without one); the next
        :meth:`wait_synced` or :meth:`finish` waits for it."""
        if not self._background:
            fsync(fileno)
            return
        self._syncs.append(self._executor().submit(fsync, fileno))

    def wait_synced(self) -> None:
        """Wait for the chunks being written and the fsyncs started by :meth:`sync_later`."""
        self.wait()
        _settle(self._syncs)

    def finish(self) -> None:
        """Write the last chunk, the summary section and the footer (and stop the
        writer's thread)."""
        self._finalize()
        try:
            self.wait_synced()
        finally:
            if self._pool is not None:
                self._pool.shutdown(wait=True)
                self._pool = None
        self._out.write(_record(OP_DATA_END, _U32.pack(0)))
        summary_start = self._out.tell()
        groups: list[tuple[int, bytes]] = [
            (OP_SCHEMA, b"".join(self._schemas)),
            (OP_CHANNEL, b"".join(self._channels)),
            (OP_STATISTICS, self._statistics()),
            (OP_CHUNK_INDEX, b"".join(self._chunk_indexes)),
            (OP_ATTACHMENT_INDEX, b"".join(self._attachment_indexes)),
            (OP_METADATA_INDEX, b"".join(self._metadata_indexes)),
        ]
        summary = b""
        offsets = b""
        for op, group in groups:
            offsets += _record(
                OP_SUMMARY_OFFSET,
                struct.pack("<B", op)
                + _U64.pack(summary_start + len(summary))
                + _U64.pack(len(group)),
            )
            summary += group
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        crc = zlib.crc32(summary)
        crc = zlib.crc32(
            struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start), crc
        )
        self._out.write(summary)
        footer = _U64.pack(summary_start) + _U64.pack(summary_offset_start) + _U32.pack(crc)
        self._out.write(_record(OP_FOOTER, footer) + MAGIC)

    # -- internals -----------------------------------------------------------------------
    def _statistics(self) -> bytes:
        counts = b"".join(_U16.pack(k) + _U64.pack(v) for k, v in self._counts.items())
        body = (
            _U64.pack(self._message_count)
            + _U16.pack(len(self._schemas))
            + _U32.pack(len(self._channels))
            + _U32.pack(self._n_attachments)
            + _U32.pack(self._n_metadata)
            + _U32.pack(self._n_chunks)
            + _U64.pack(self._start_time)
            + _U64.pack(self._end_time)
            + _U32.pack(len(counts))
            + counts
        )
        return _record(OP_STATISTICS, body)

    def _maybe_finalize(self) -> None:
        if self._size > self._chunk_size:
            self._finalize(wait=False)

    def _finalize(self, wait: bool = True) -> None:
        """Close the chunk in progress: at once (after the chunks before it), or, with
        ``wait=False`` and a writer's thread, on that thread while this one goes on. The
        bytes are the same: one thread writes the stream at a time, in chunk order."""
        sync = wait or not self._background
        if sync:
            self.wait()  # (the chunks before it first, and the stream is this thread's)
        if self._n_messages == 0:
            return
        self._n_chunks += 1
        job = (self._parts, self._t0, self._t1, self._indexes)
        self._reset_chunk()
        if sync:
            self._write_chunk(*job)
        else:
            self._writes.append(self._executor().submit(self._write_chunk_after, *job))

    def _write_chunk_after(self, *job: Any) -> None:
        """:meth:`_write_chunk` on the writer's thread, unless a chunk before it failed
        (then nothing more is written: the file stops where the failure left it, as it
        does when a chunk fails on the calling thread)."""
        if self._thread_failed:
            raise OSError("not written: a chunk before it failed")
        try:
            self._write_chunk(*job)
        except BaseException:
            self._thread_failed = True
            raise

    def _executor(self) -> ThreadPoolExecutor:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="mcap-chunks")
        return self._pool

    def _write_chunk(
        self,
        parts: list[bytes | bytearray],
        t0: int,
        t1: int,
        chunk_indexes: dict[int, list[tuple[int, int] | np.ndarray]],
    ) -> None:
        raw = parts[0] if len(parts) == 1 else b"".join(parts)
        packed = zstandard.compress(raw)  # (zstd and crc32 let other threads run)
        head = (
            _U64.pack(t0)
            + _U64.pack(t1)
            + _U64.pack(len(raw))
            + _U32.pack(zlib.crc32(raw))
            + _s("zstd")
            + _U64.pack(len(packed))
        )
        chunk_start = self._out.tell()
        chunk_len = 9 + len(head) + len(packed)
        self._out.write(struct.pack("<BQ", OP_CHUNK, len(head) + len(packed)) + head)
        self._out.write(packed)
        index_start = chunk_start + chunk_len
        indexes = b""
        offsets = b""
        for channel_id, entries in chunk_indexes.items():
            offsets += _U16.pack(channel_id) + _U64.pack(index_start + len(indexes))
            pairs = _pairs(entries)  # (time, offset) pairs
            indexes += _record(
                OP_MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(len(pairs)) + pairs
            )
        self._out.write(indexes)
        self._chunk_indexes.append(
            _record(
                OP_CHUNK_INDEX,
                _U64.pack(t0)
                + _U64.pack(t1)
                + _U64.pack(chunk_start)
                + _U64.pack(chunk_len)
                + _U32.pack(len(offsets))
                + offsets
                + _U64.pack(len(indexes))
                + _s("zstd")
                + _U64.pack(len(packed))
                + _U64.pack(len(raw)),
            )
        )
