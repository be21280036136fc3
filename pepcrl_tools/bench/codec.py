"""``bench record --codec``: our MCAP writer and reader against the ``mcap`` package's.

On one recorded log file (the part ``bench record`` just wrote):

* **writer**: the file's messages written again, with the same calls (header, every
  schema and channel, every message, finish), by :class:`recorders.mcap_writer.McapWriter`
  and by ``mcap.writer.Writer`` (zstd chunks of the same size), in alternating rounds;
  microseconds per message, and whether the two outputs are the same bytes;
* **background encoding**: the hand-written ``Background`` encoder
  (:func:`recorders.schema.encode_background`) against upb's own (the message built
  from lists and serialized), on the log's background frames: microseconds per frame;
* **compression**: zstd over the log's chunk contents (as the writer compresses them,
  1 MiB at a time), in microseconds per step: the most that compressing off the
  stepping thread could save (zstd releases the GIL; libsumo does not);
* **reader, throughput**: every record walked and every chunk decompressed and checked
  (CRCs) by our :func:`recorders.scan_file` against ``mcap``'s ``iter_messages``
  (seeking reader, CRCs validated), messages per second; and the steps loaded for
  analysis: our :func:`recorders.steps_frame` (pursuer-steps into Polars) against
  ``mcap``'s messages decoded with protobuf's ``Step.FromString`` (no table built, so
  the library's side of that figure is a lower bound on its cost);
* **reader, recovery**: the file cut at 50 % and 90 %, 4 bytes flipped at 25 % and one
  at 90 % of its data; per case, the finished episodes each reader gets back (an episode
  counts when its summary message is read; ``mcap``'s readers stop at the first error),
  with ``mcap``'s seeking reader and its non-seeking (streaming) reader.
"""

from __future__ import annotations

import io
import statistics
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True, kw_only=True)
class RecoveryRow:
    case: str
    ours: int
    """Finished episodes our reader returns."""
    mcap_seeking: int
    """Finished episodes (summaries) ``mcap``'s seeking reader yields before it stops."""
    mcap_stream: int
    """The same for ``mcap``'s non-seeking reader."""
    mcap_error: str
    """What stopped ``mcap``'s seeking reader ('' if nothing)."""


@dataclass(frozen=True, kw_only=True)
class CodecFigures:
    messages: int
    episodes: int
    ours_write_us: list[float]
    """Microseconds per message, one figure per round."""
    mcap_write_us: list[float]
    same_bytes: bool
    ours_scan_mps: list[float]
    """Messages per second, walking and checking the whole file."""
    mcap_scan_mps: list[float]
    ours_steps_rows_s: list[float]
    """Pursuer-steps per second into Polars (``steps_frame``)."""
    mcap_decode_rows_s: list[float]
    """Pursuer-steps per second, Step messages decoded by protobuf after ``mcap``'s read."""
    hand_bg_us: list[float] = field(default_factory=list)
    """Microseconds per background frame, hand-written encoder."""
    upb_bg_us: list[float] = field(default_factory=list)
    """Microseconds per background frame, upb's encoder."""
    zstd_us_per_step: list[float] = field(default_factory=list)
    """Microseconds of zstd compression per step (frames of the file), per round."""
    recovery: list[RecoveryRow] = field(default_factory=list)

    @staticmethod
    def med(v: list[float]) -> float:
        return statistics.median(v)


def _messages(path: Path) -> tuple[list[Any], list[Any], list[Any]]:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        msgs = [m for _, _, m in reader.iter_messages(log_time_order=False)]
    return list(summary.schemas.values()), list(summary.channels.values()), msgs


def _write_ours(schemas: list[Any], channels: list[Any], msgs: list[Any]) -> bytes:
    from recorders.mcap_writer import McapWriter

    out = io.BytesIO()
    w = McapWriter(out)
    w.start(profile="pepcrl", library="bench")
    for s in schemas:
        w.register_schema(s.name, s.encoding, s.data)
    for c in channels:
        w.register_channel(c.topic, c.message_encoding, c.schema_id, dict(c.metadata))
    for m in msgs:
        w.add_message(m.channel_id, m.log_time, m.data, m.publish_time, m.sequence)
    w.finish()
    return out.getvalue()


def _write_mcap(schemas: list[Any], channels: list[Any], msgs: list[Any]) -> bytes:
    from mcap.writer import Writer

    out = io.BytesIO()
    w = Writer(out, chunk_size=1024 * 1024)
    w.start(profile="pepcrl", library="bench")
    for s in schemas:
        w.register_schema(s.name, s.encoding, s.data)
    for c in channels:
        w.register_channel(c.topic, c.message_encoding, c.schema_id, dict(c.metadata))
    for m in msgs:
        w.add_message(m.channel_id, m.log_time, m.data, m.publish_time, m.sequence)
    w.finish()
    return out.getvalue()


def _mcap_count(data: bytes, seeking: bool) -> tuple[int, int, str]:
    """(messages, summaries) ``mcap`` yields from ``data`` before it stops, and why."""
    from mcap.reader import NonSeekingReader, SeekingReader

    n = summaries = 0
    err = ""
    try:
        stream = io.BytesIO(data)
        reader: Any = (
            SeekingReader(stream, validate_crcs=True)
            if seeking
            else NonSeekingReader(stream, validate_crcs=True)
        )
        for _, channel, _ in reader.iter_messages(log_time_order=False):
            n += 1
            summaries += channel.topic == "/episode/summary"
    except Exception as exc:  # every error mcap raises on a bad file ends its read
        err = f"{type(exc).__name__}: {str(exc)[:60]}"
    return n, summaries, err


def _mcap_decode_rows(data: bytes) -> int:
    from mcap.reader import make_reader

    from recorders.schema import MESSAGES

    step = MESSAGES["Step"]
    rows = 0
    for _, _, m in make_reader(io.BytesIO(data)).iter_messages(topics=["/episode/step"]):
        rows += len(step.FromString(m.data).pursuers.lane)
    return rows


def compare(run_dir: Path, *, rounds: int = 3) -> CodecFigures:
    """The figures above, on the first ``part-*.mcap`` of ``run_dir``."""
    from recorders import scan_file, steps_frame

    path = sorted(run_dir.glob("part-*.mcap"))[0]
    data = path.read_bytes()
    schemas, channels, msgs = _messages(path)
    n = len(msgs)
    ours_w, mcap_w, ours_s, mcap_s, ours_r, mcap_r = [], [], [], [], [], []
    same = True
    clock = time.perf_counter
    for _ in range(rounds):
        t = clock()
        a = _write_ours(schemas, channels, msgs)
        ours_w.append((clock() - t) / n * 1e6)
        t = clock()
        b = _write_mcap(schemas, channels, msgs)
        mcap_w.append((clock() - t) / n * 1e6)
        same &= a == b
        t = clock()
        info = scan_file(path)
        ours_s.append(n / (clock() - t))
        t = clock()
        count, _, err = _mcap_count(data, seeking=True)
        mcap_s.append(count / (clock() - t))
        if err:
            raise RuntimeError(f"mcap cannot read the intact log: {err}")
        t = clock()
        rows = steps_frame(path).collect().height
        ours_r.append(rows / (clock() - t))
        t = clock()
        rows_m = _mcap_decode_rows(data)
        mcap_r.append(rows_m / (clock() - t))
    hand_bg, upb_bg = _background(msgs, channels, rounds)
    zstd_us = _zstd(msgs, channels, rounds)
    recovery = _recovery(path, data)
    return CodecFigures(messages=n, episodes=len(info.episodes), ours_write_us=ours_w,
                        mcap_write_us=mcap_w, same_bytes=same, ours_scan_mps=ours_s,
                        mcap_scan_mps=mcap_s, ours_steps_rows_s=ours_r,
                        mcap_decode_rows_s=mcap_r, hand_bg_us=hand_bg, upb_bg_us=upb_bg,
                        zstd_us_per_step=zstd_us, recovery=recovery)  # fmt: skip


def _zstd(msgs: list[Any], channels: list[Any], rounds: int) -> list[float]:
    """µs of zstd per step: the messages' records compressed 1 MiB at a time."""
    import struct

    import zstandard

    step_id = next((c.id for c in channels if c.topic == "/episode/step"), None)
    steps = sum(1 for m in msgs if m.channel_id == step_id) or 1
    head = struct.Struct("<BQHIQQ")
    pieces, cur, size = [], [], 0
    for m in msgs:
        rec = head.pack(5, 22 + len(m.data), m.channel_id, m.sequence, m.log_time,
                        m.publish_time) + m.data  # fmt: skip
        cur.append(rec)
        size += len(rec)
        if size > 1024 * 1024:
            pieces.append(b"".join(cur))
            cur, size = [], 0
    if cur:
        pieces.append(b"".join(cur))
    out = []
    for _ in range(rounds):
        t = time.perf_counter()
        for p in pieces:
            zstandard.compress(p)
        out.append((time.perf_counter() - t) / steps * 1e6)
    return out


def _background(msgs: list[Any], channels: list[Any], rounds: int) -> tuple[list[float], ...]:
    """µs per frame of both background encoders, on the log's own background frames
    (decoded back to float32 arrays first); raises if their bytes ever differ."""
    import numpy as np

    from recorders.schema import MESSAGES, encode_background

    cls = MESSAGES["Background"]
    bg_id = next((c.id for c in channels if c.topic == "/episode/background"), None)
    frames = []
    for m in msgs:
        if m.channel_id == bg_id:
            b = cls.FromString(m.data)
            xy = np.stack([np.array(b.x, np.float32), np.array(b.y, np.float32)], axis=1)
            frames.append((b.episode_id, b.step, xy))
    if not frames:
        return [], []
    for e, s, xy in frames[:50]:
        upb = cls(episode_id=e, step=s, x=xy[:, 0].tolist(), y=xy[:, 1].tolist())
        if upb.SerializeToString() != encode_background(e, s, xy):
            raise RuntimeError("the hand-written Background encoder differs from upb's")
    hand, upb_t = [], []
    clock = time.perf_counter
    for _ in range(rounds):
        t = clock()
        for e, s, xy in frames:
            encode_background(e, s, xy)
        hand.append((clock() - t) / len(frames) * 1e6)
        t = clock()
        for e, s, xy in frames:
            cls(episode_id=e, step=s, x=xy[:, 0].tolist(), y=xy[:, 1].tolist()).SerializeToString()
        upb_t.append((clock() - t) / len(frames) * 1e6)
    return hand, upb_t


def _recovery(path: Path, data: bytes) -> list[RecoveryRow]:
    from mcap.reader import make_reader

    from recorders import scan_file

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    first = chunks[0].chunk_start_offset
    last = chunks[-1].chunk_start_offset + chunks[-1].chunk_length

    def at(share: float) -> int:
        return first + int((last - first) * share)

    cases: dict[str, tuple[bytes, dict[int, int]]] = {
        "intact": (data, {}),
        "cut at 50 %": (data[: at(0.5)], {}),
        "cut at 90 %": (data[: at(0.9)], {}),
        "4 bytes flipped at 25 %": (data, {at(0.25) + i: 0x5A for i in range(4)}),
        "1 byte flipped at 90 %": (data, {at(0.9): 0x01}),
    }
    rows = []
    with tempfile.TemporaryDirectory(prefix="pepcrl-codec-") as tmp:
        for name, (base, flips) in cases.items():
            bad = bytearray(base)
            for pos, mask in flips.items():
                bad[pos] ^= mask
            p = Path(tmp) / "bad.mcap"
            p.write_bytes(bytes(bad))
            try:
                ours = len(scan_file(p).episodes)
            except Exception:  # a file ours refuses outright counts as nothing recovered
                ours = 0
            _, seek, err = _mcap_count(bytes(bad), seeking=True)
            _, stream, _ = _mcap_count(bytes(bad), seeking=False)
            rows.append(RecoveryRow(case=name, ours=ours, mcap_seeking=seek,
                                    mcap_stream=stream, mcap_error=err))  # fmt: skip
    return rows


def report(f: CodecFigures, console: Any) -> None:
    """Print the codec figures with rich (median of the rounds, min-max beside)."""
    from rich.table import Table

    def fig(v: list[float], fmt: str) -> str:
        if not v:
            return "-"
        return f"{format(statistics.median(v), fmt)} ({format(min(v), fmt)}-{format(max(v), fmt)})"

    t = Table(
        title=f"codec: ours vs the mcap package, one log file ({f.messages:,} messages, "
        f"{f.episodes} episodes), median (min-max) of {len(f.ours_write_us)} rounds"
    )
    for col in ("figure", "ours", "mcap package", "ours / mcap"):
        t.add_column(col, justify="left" if col == "figure" else "right")

    def ratio(a: list[float], b: list[float]) -> str:
        return f"{statistics.median(a) / statistics.median(b):.2f}x" if a and b else "-"

    t.add_row("writer, us/message (lower is better)", fig(f.ours_write_us, ".2f"),
              fig(f.mcap_write_us, ".2f"), ratio(f.ours_write_us, f.mcap_write_us))  # fmt: skip
    t.add_row("writer, same bytes", "", "", "yes" if f.same_bytes else "NO")
    t.add_row("Background encoding, us/frame (hand vs upb)", fig(f.hand_bg_us, ".2f"),
              fig(f.upb_bg_us, ".2f"), ratio(f.hand_bg_us, f.upb_bg_us))  # fmt: skip
    t.add_row("zstd compression, us/step (off-thread could save at most this)",
              fig(f.zstd_us_per_step, ".2f"), "", "")  # fmt: skip
    t.add_row("reader, whole-file walk with CRCs, messages/s", fig(f.ours_scan_mps, ",.0f"),
              fig(f.mcap_scan_mps, ",.0f"), ratio(f.ours_scan_mps, f.mcap_scan_mps))  # fmt: skip
    t.add_row("reader, steps loaded, pursuer-steps/s (mcap: decode only)",
              fig(f.ours_steps_rows_s, ",.0f"), fig(f.mcap_decode_rows_s, ",.0f"),
              ratio(f.ours_steps_rows_s, f.mcap_decode_rows_s))  # fmt: skip
    console.print(t)
    r = Table(title="codec: finished episodes recovered from a damaged copy of the file")
    left = ("case", "what stopped mcap (seeking)")
    for col in ("case", "ours", "mcap seeking", "mcap streaming", left[1]):
        r.add_column(col, justify="left" if col in left else "right")
    for row in f.recovery:
        r.add_row(row.case, str(row.ours), str(row.mcap_seeking), str(row.mcap_stream),
                  row.mcap_error)  # fmt: skip
    console.print(r)
