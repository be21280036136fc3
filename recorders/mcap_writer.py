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

import struct
import zlib
from typing import IO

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


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


class McapWriter:
    """Writes an MCAP file to ``stream`` (not closed by :meth:`finish`)."""

    def __init__(self, stream: IO[bytes], *, chunk_size: int = 1024 * 1024) -> None:
        self._out = stream
        self._chunk_size = chunk_size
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
        self._parts: list[bytes] = []
        self._size = 0
        self._indexes: dict[int, list[tuple[int, int]]] = {}
        self._n_messages = 0
        self._t0 = 0
        self._t1 = 0

    def _chunk_add(self, record: bytes) -> None:
        self._parts.append(record)
        self._size += len(record)

    # -- the API of mcap.writer.Writer that the log uses ----------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        self._out.write(MAGIC + _record(OP_HEADER, _s(profile) + _s(library)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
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
            self._finalize()

    def flush(self) -> None:
        """Close the chunk in progress (if it holds a message) and flush the stream."""
        self._finalize()
        self._out.flush()

    def finish(self) -> None:
        """Write the last chunk, the summary section and the footer."""
        self._finalize()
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
            self._finalize()

    def _finalize(self) -> None:
        if self._n_messages == 0:
            return
        self._n_chunks += 1
        raw = b"".join(self._parts)
        packed = zstandard.compress(raw)
        chunk = _record(
            OP_CHUNK,
            _U64.pack(self._t0)
            + _U64.pack(self._t1)
            + _U64.pack(len(raw))
            + _U32.pack(zlib.crc32(raw))
            + _s("zstd")
            + _U64.pack(len(packed))
            + packed,
        )
        chunk_start = self._out.tell()
        self._out.write(chunk)
        index_start = chunk_start + len(chunk)
        indexes = b""
        offsets = b""
        for channel_id, entries in self._indexes.items():
            offsets += _U16.pack(channel_id) + _U64.pack(index_start + len(indexes))
            pairs = np.array(entries, "<u8").tobytes()  # (time, offset) pairs
            indexes += _record(
                OP_MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(len(pairs)) + pairs
            )
        self._out.write(indexes)
        self._chunk_indexes.append(
            _record(
                OP_CHUNK_INDEX,
                _U64.pack(self._t0)
                + _U64.pack(self._t1)
                + _U64.pack(chunk_start)
                + _U64.pack(len(chunk))
                + _U32.pack(len(offsets))
                + offsets
                + _U64.pack(len(indexes))
                + _s("zstd")
                + _U64.pack(len(packed))
                + _U64.pack(len(raw)),
            )
        )
        self._reset_chunk()
