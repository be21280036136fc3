"""The lean MCAP writer writes exactly what the reference ``mcap`` writer writes."""

from __future__ import annotations

import io

import numpy as np
import pytest
from mcap.writer import Writer

from recorders.mcap_writer import McapWriter


def _drive(w, rng: np.random.Generator) -> None:
    w.start(profile="pepcrl", library="lib")
    w.add_metadata("pepcrl.log", {"schema_version": "1.0", "run_id": "r", "é": "ü"})
    w.add_attachment(create_time=0, log_time=5, name="net.xml", media_type="application/xml",
                     data=bytes(rng.integers(0, 256, 3000, dtype=np.uint8)))  # fmt: skip
    schemas = [w.register_schema(f"s{k}", "protobuf", bytes([k]) * 50) for k in range(3)]
    channels = [w.register_channel(f"/t{k}", "protobuf", schemas[k % 3]) for k in range(5)]
    seq = [0] * len(channels)
    t = 0
    for i in range(4000):
        c = int(rng.integers(0, len(channels)))
        t += int(rng.integers(0, 3)) * 1_000_000_000
        size = int(rng.choice([0, 10, 300, 5000]))
        w.add_message(channels[c], log_time=t, data=rng.bytes(size), publish_time=t,
                      sequence=seq[c])  # fmt: skip
        seq[c] += 1
        if i % 701 == 0:
            w.flush()
        if i == 2000:
            w.add_metadata("late", {})
            w.add_attachment(create_time=1, log_time=t, name="x", media_type="", data=b"")
    w.finish()


@pytest.mark.parametrize("chunk_size", [1024 * 1024, 4096, 1])
def test_lean_writer_matches_the_reference_byte_for_byte(chunk_size: int) -> None:
    ours, theirs = io.BytesIO(), io.BytesIO()
    _drive(McapWriter(ours, chunk_size=chunk_size), np.random.default_rng(1))
    _drive(Writer(theirs, chunk_size=chunk_size), np.random.default_rng(1))
    assert ours.getvalue() == theirs.getvalue()


def test_lean_writer_with_no_message() -> None:
    ours, theirs = io.BytesIO(), io.BytesIO()
    for w in (McapWriter(ours), Writer(theirs)):
        w.start(profile="p", library="l")
        w.register_schema("s", "protobuf", b"x")
        w.finish()
    assert ours.getvalue() == theirs.getvalue()


def _drive_batches(w: McapWriter, rng: np.random.Generator, reference: Writer) -> None:
    """Messages on three interleaved channels, given to ``w`` in batches of 1 to 300 and to
    ``reference`` one by one; both flushed between some batches."""
    for x in (w, reference):
        x.start(profile="pepcrl", library="lib")
        schema = x.register_schema("s", "protobuf", b"x" * 20)
        channels = [x.register_channel(f"/t{k}", "protobuf", schema) for k in range(3)]
    seq = [0, 0, 0]
    t = 0
    for b in range(40):
        cs, ts, ds, ss = [], [], [], []
        for _ in range(int(rng.choice([1, 2, 7, 64, 300]))):
            c = int(rng.choice(3, p=[0.6, 0.3, 0.1]))
            t += int(rng.integers(0, 2)) * 1_000_000_000
            cs.append(channels[c])
            ts.append(t)
            ds.append(rng.bytes(int(rng.choice([0, 5, 200, 3000]))))
            ss.append(seq[c])
            seq[c] += 1
        w.add_batch(cs, ts, ds, ss)
        for c, t_, d, s_ in zip(cs, ts, ds, ss, strict=True):
            reference.add_message(c, log_time=t_, data=d, publish_time=t_, sequence=s_)
        if b % 9 == 8:
            w.flush()
            reference.flush()
    w.finish()
    reference.finish()


@pytest.mark.parametrize("chunk_size", [1024 * 1024, 20_000, 4096, 1])
def test_a_batch_of_messages_writes_what_message_by_message_writes(chunk_size: int) -> None:
    """add_batch gives the reference writer's bytes, message by message, for batches that
    straddle chunk boundaries (at size 1 every message closes its own chunk)."""
    ours, theirs = io.BytesIO(), io.BytesIO()
    _drive_batches(
        McapWriter(ours, chunk_size=chunk_size),
        np.random.default_rng(7),
        Writer(theirs, chunk_size=chunk_size),
    )
    assert ours.getvalue() == theirs.getvalue()


def test_a_batch_with_mismatched_columns_is_refused() -> None:
    w = McapWriter(io.BytesIO())
    w.start(profile="p", library="l")
    with pytest.raises(ValueError, match="differ"):
        w.add_batch([1, 1], [0, 0], [b"a"], [0, 1])
