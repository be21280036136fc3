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
