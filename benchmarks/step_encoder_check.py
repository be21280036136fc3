"""Would a hand-written Step encoder beat upb's (issue 17, item 3)? Measured: no.

A hand-written encoder of the ``Step`` message (the wire format written directly, as
:func:`recorders.schema.encode_background` does for ``Background``) is checked for the
same bytes as the writer's path (fields as dicts, built and serialized by upb) on every
frame of the committed fixture episodes (``tests/framefix.py``), then both are timed in
alternating rounds. upb's path stays in the writer while it is not slower.

    .venv/bin/python benchmarks/step_encoder_check.py
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import struct
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from recorders.schema import _varint  # noqa: E402

_D = struct.Struct("<d")


def _packed_varints(field: int, values: list[int]) -> bytes:
    if not values:
        return b""
    body = b"".join([_varint(v) for v in values])
    return _varint(field << 3 | 2) + _varint(len(body)) + body


def _pf(field: int, arr: np.ndarray) -> bytes:
    if arr.size == 0:
        return b""
    data = np.ascontiguousarray(arr, "<f4").tobytes()
    return _varint(field << 3 | 2) + _varint(len(data)) + data


def _sint(values: list[int]) -> list[int]:
    return [(v << 1) ^ (v >> 63) for v in values]


def encode_step(episode_id: int, frame: Any) -> bytes:
    """A Step without captures, written directly (wire format of recorders.schema)."""
    p = b"".join((
        _packed_varints(1, _sint(frame.pursuer_lane.tolist())),
        _pf(2, frame.pursuer_pos), _pf(3, frame.pursuer_xy[:, 0]),
        _pf(4, frame.pursuer_xy[:, 1]), _pf(5, frame.pursuer_speed),
        _pf(6, frame.pursuer_angle), _packed_varints(7, _sint(frame.pursuer_action.tolist())),
        _pf(8, frame.pursuer_reward), _packed_varints(9, _sint(frame.pursuer_target.tolist())),
        _pf(10, frame.pursuer_distance),
    ))  # fmt: skip
    e = b"".join((
        _packed_varints(1, _sint(frame.evader_lane.tolist())),
        _pf(2, frame.evader_pos), _pf(3, frame.evader_xy[:, 0]), _pf(4, frame.evader_xy[:, 1]),
        _pf(5, frame.evader_speed), _pf(6, frame.evader_angle),
        _packed_varints(7, [int(b) for b in frame.evader_captured.tolist()]),
    ))  # fmt: skip
    out = []
    if episode_id:
        out.append(b"\x08" + _varint(episode_id))
    if int(frame.step):
        out.append(b"\x10" + _varint(int(frame.step)))
    if float(frame.sim_time) != 0.0:
        out.append(b"\x19" + _D.pack(float(frame.sim_time)))
    out.append(b"\x22" + _varint(len(p)) + p)
    out.append(b"\x2a" + _varint(len(e)) + e)
    out.append(_packed_varints(6, [v if v >= 0 else v + (1 << 64) for v in frame.bv.tolist()]))
    flags = (int(frame.teleports), int(frame.agent_teleports), int(bool(frame.terminated)),
             int(bool(frame.truncated)))  # fmt: skip
    for field, v in zip((8, 9, 10, 11), flags, strict=True):
        if v:
            out.append(_varint(field << 3) + _varint(v))
    return b"".join(out)


class _Capture:
    """Stands in for the log: keeps the bytes of each Step the writer serializes."""

    def __init__(self) -> None:
        self.out: list[bytes] = []

    def _write(self, topic: str, msg: Any, clock: int) -> None:
        if topic == "/episode/step":
            self.out.append(msg.SerializeToString())

    def _write_bytes(self, *args: Any) -> None:
        pass


def main() -> None:
    import framefix

    from recorders.episode_writer import EpisodeWriter

    frames = [f for spec in framefix.EPISODES for f in framefix.play(*spec)[0]]
    # without captures, and without background positions (a message of its own)
    frames = [dataclasses.replace(f, background_xy=None) for f in frames if not f.captures]
    log = _Capture()
    ew = EpisodeWriter.__new__(EpisodeWriter)
    ew._log, ew._id, ew._clock0 = log, 7, 0  # type: ignore[assignment]

    def upb_step(f: Any) -> bytes:
        log.out.clear()
        ew._encode(f, None, None, None, None)
        return log.out[0]

    differ = sum(upb_step(f) != encode_step(7, f) for f in frames)
    print(f"{len(frames)} fixture frames, {differ} with different bytes")
    upb_t, hand_t = [], []
    for _ in range(3):
        t = time.perf_counter()
        for f in frames:
            upb_step(f)
        upb_t.append((time.perf_counter() - t) / len(frames) * 1e6)
        t = time.perf_counter()
        for f in frames:
            encode_step(7, f)
        hand_t.append((time.perf_counter() - t) / len(frames) * 1e6)
    print(f"upb (the writer's path, dicts to upb, serialized): median "
          f"{statistics.median(upb_t):.1f} us/frame ({min(upb_t):.1f}-{max(upb_t):.1f}); "
          f"hand-written Step: {statistics.median(hand_t):.1f} ({min(hand_t):.1f}-"
          f"{max(hand_t):.1f}); load {os.getloadavg()[0]:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
