"""Why the log is protobuf: the same frames in three encodings, measured.

Each encoding writes the step frames into an MCAP file in memory (zstd chunks of the
writer's default size) and reads them back into numpy arrays:

* ``protobuf``: this package's format (packed repeated fields), through
  :class:`recorders.LogWriter` and :func:`recorders.open_run`;
* ``raw``: every array's little-endian bytes concatenated, no schema (the fastest
  conceivable, unreadable to generic tools);
* ``json``: one JSON object of lists per frame.

Reading uses the same MCAP record walker for all three (this package's), so the
figures compare the encodings, not the readers; the scan that lists episodes before
loading one is not timed.

Used by ``pepcrl-tools bench record``; nothing here is part of the log format.
"""

from __future__ import annotations

import io
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from pepcrl_tools.sim.types import EpisodeSummary, StepFrame
from recorders.reader import _walk, open_run
from recorders.writer import LogWriter

_ARRAYS = (
    "pursuer_lane",
    "pursuer_pos",
    "pursuer_xy",
    "pursuer_speed",
    "pursuer_angle",
    "pursuer_action",
    "pursuer_reward",
    "pursuer_target",
    "pursuer_distance",
    "evader_lane",
    "evader_pos",
    "evader_xy",
    "evader_speed",
    "evader_angle",
    "evader_captured",
    "bv",
)


@dataclass(frozen=True, kw_only=True)
class EncodingFigures:
    name: str
    bytes_per_step: float
    """Bytes of the whole MCAP file (zstd) per frame."""
    write_us_per_step: float
    """Encoding plus MCAP writing, microseconds per frame."""
    read_us_per_step: float
    """Reading back into numpy arrays, microseconds per frame."""


def _arrays(f: StepFrame) -> list[np.ndarray]:
    out = [np.asarray(getattr(f, name)) for name in _ARRAYS]
    if f.background_xy is not None:
        out.append(np.asarray(f.background_xy, np.float32))
    return out


def _protobuf(frames: list[StepFrame], meta: dict, summary: EpisodeSummary) -> EncodingFigures:
    buf = io.BytesIO()
    t0 = time.perf_counter()
    w = LogWriter(buf, net_xml=None, wall_times=False)
    ep = w.begin_episode(meta)
    for f in frames:
        ep.write_step(f)
    ep.end(summary)
    w.close()
    t_write = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="pepcrl-enc-") as tmp:
        path = Path(tmp) / "protobuf.mcap"
        path.write_bytes(buf.getvalue())
        run = open_run(path)  # the scan listing episodes is not timed: raw/json have none
        t0 = time.perf_counter()
        data = run.load_episode(run.episodes[0])
        t_read = time.perf_counter() - t0
    assert data.n_frames == len(frames)
    n = len(frames)
    return EncodingFigures(
        name="protobuf",
        bytes_per_step=len(buf.getvalue()) / n,
        write_us_per_step=t_write / n * 1e6,
        read_us_per_step=t_read / n * 1e6,
    )


def _generic(name: str, frames: list[StepFrame]) -> EncodingFigures:
    buf = io.BytesIO()
    t0 = time.perf_counter()
    w = Writer(buf, compression=CompressionType.ZSTD)
    w.start()
    sid = w.register_schema(
        "frame", "jsonschema" if name == "json" else "", b"{}" if name == "json" else b""
    )
    cid = w.register_channel("/episode/step", "json" if name == "json" else "raw", sid)
    for i, f in enumerate(frames):
        if name == "json":
            obj = {k: np.asarray(getattr(f, k)).tolist() for k in _ARRAYS}
            obj["step"], obj["sim_time"] = f.step, f.sim_time
            if f.background_xy is not None:
                obj["background_xy"] = f.background_xy.tolist()
            data = json.dumps(obj).encode()
        else:
            data = b"".join(a.tobytes() for a in _arrays(f))
        w.add_message(cid, log_time=i, data=data, publish_time=i)
    w.finish()
    t_write = time.perf_counter() - t0
    shapes = [
        (np.asarray(getattr(frames[0], k)).dtype, np.shape(getattr(frames[0], k))) for k in _ARRAYS
    ]
    has_bg = frames[0].background_xy is not None
    sizes = [(dtype, int(np.prod(shape))) for dtype, shape in shapes]
    out: list[list[np.ndarray]] = []

    def visit(_topic: str, _t: int, _seq: int, body: memoryview) -> None:
        if name == "json":
            obj = json.loads(bytes(body))
            out.append([np.asarray(obj[k]) for k in _ARRAYS])
        else:
            raw = bytes(body)
            arrays, off = [], 0
            for dtype, count in sizes:
                arrays.append(np.frombuffer(raw, dtype, count=count, offset=off))
                off += count * dtype.itemsize
            if has_bg:
                arrays.append(np.frombuffer(raw, np.float32, offset=off).reshape(-1, 2))
            out.append(arrays)

    t0 = time.perf_counter()
    _walk(Path(f"<{name}>"), buf.getvalue(), visit)  # the same record walker as ours
    t_read = time.perf_counter() - t0
    assert len(out) == len(frames)
    n = len(frames)
    return EncodingFigures(
        name=name,
        bytes_per_step=len(buf.getvalue()) / n,
        write_us_per_step=t_write / n * 1e6,
        read_us_per_step=t_read / n * 1e6,
    )


def compare_encodings(
    frames: list[StepFrame], meta: dict, summary: EpisodeSummary
) -> list[EncodingFigures]:
    """protobuf (ours), raw bytes and JSON on the same frames (background included if the
    frames have it; frames must share one background count for ``raw``)."""
    return [_protobuf(frames, meta, summary), _generic("raw", frames), _generic("json", frames)]
