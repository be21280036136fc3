"""Would a hand-written Step encoder beat upb's (issue 17, item 3)? Measured: no.

Two hand-written encoders of the ``Step`` message (the wire format written directly, as
:func:`recorders.schema.encode_background` does for ``Background``) are checked for the
same bytes as the writer's path (fields as dicts, built and serialized by upb) on every
frame of the committed fixture episodes (``tests/framefix.py``), then all three are timed
in alternating rounds (median and range of 15):

* ``encode_step``: every packed field from its own list (session 10: 70 vs upb's 75
  us/frame under load);
* ``encode_step_vec``: the float fields of each side as one float32 array's bytes, cut
  at the field boundaries behind cached keys and lengths, and BV_t as one ``uint8``
  cast.

Session 13, idle machine, 290 fixture frames (``benchmarks/step-encoder-session13.log``):
upb 26.1 us/frame, per-field lists 37.3, vectorized 30.2 (medians of 15 rounds).

upb's path stays in the writer while it is not slower: the ``tolist()`` calls it needs
cost less than the Python that replaces them.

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


def _head(episode_id: int, frame: Any, p: bytes, e: bytes) -> list[bytes]:
    """Step's fields 1-5: episode id, step, sim time, the Pursuers and Evaders bodies."""
    out = []
    if episode_id:
        out.append(b"\x08" + _varint(episode_id))
    if int(frame.step):
        out.append(b"\x10" + _varint(int(frame.step)))
    if float(frame.sim_time) != 0.0:
        out.append(b"\x19" + _D.pack(float(frame.sim_time)))
    out.append(b"\x22" + _varint(len(p)) + p)
    out.append(b"\x2a" + _varint(len(e)) + e)
    return out


def _tail(frame: Any) -> list[bytes]:
    """Step's fields 8-11 (no captures: field 7 is left out)."""
    flags = (int(frame.teleports), int(frame.agent_teleports), int(bool(frame.terminated)),
             int(bool(frame.truncated)))  # fmt: skip
    return [_varint(f << 3) + _varint(v) for f, v in zip((8, 9, 10, 11), flags, strict=True) if v]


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
    out = _head(episode_id, frame, p, e)
    out.append(_packed_varints(6, [v if v >= 0 else v + (1 << 64) for v in frame.bv.tolist()]))
    return b"".join(out + _tail(frame))


_HEADS: dict[tuple[str, int], list[bytes]] = {}


def _heads(kind: str, fields: tuple[int, ...], count: int) -> list[bytes]:
    got = _HEADS.get((kind, count))
    if got is None:
        got = _HEADS[(kind, count)] = [_varint(f << 3 | 2) + _varint(4 * count) for f in fields]
    return got


def _ints(field: int, values: list[int]) -> bytes:
    return _packed_varints(field, values)


def encode_step_vec(episode_id: int, frame: Any) -> bytes:
    """A Step without captures: each side's float fields from one array's bytes."""
    n, m = len(frame.pursuer_lane), len(frame.evader_lane)
    raw = np.concatenate((
        frame.pursuer_pos, frame.pursuer_xy.T.ravel(), frame.pursuer_speed,
        frame.pursuer_angle, frame.pursuer_reward, frame.pursuer_distance,
        frame.evader_pos, frame.evader_xy.T.ravel(), frame.evader_speed, frame.evader_angle,
    ), dtype="<f4").tobytes()  # fmt: skip
    b, c = 4 * n, 4 * m
    hp = _heads("p", (2, 3, 4, 5, 6, 8, 10), n)
    p = b"".join((
        _ints(1, _sint(frame.pursuer_lane.tolist())),
        hp[0], raw[:b], hp[1], raw[b:2 * b], hp[2], raw[2 * b:3 * b], hp[3], raw[3 * b:4 * b],
        hp[4], raw[4 * b:5 * b], _ints(7, _sint(frame.pursuer_action.tolist())),
        hp[5], raw[5 * b:6 * b], _ints(9, _sint(frame.pursuer_target.tolist())),
        hp[6], raw[6 * b:7 * b],
    ))  # fmt: skip
    o = 7 * b
    he = _heads("e", (2, 3, 4, 5, 6), m)
    e = b"".join((
        _ints(1, _sint(frame.evader_lane.tolist())),
        he[0], raw[o:o + c], he[1], raw[o + c:o + 2 * c], he[2], raw[o + 2 * c:o + 3 * c],
        he[3], raw[o + 3 * c:o + 4 * c], he[4], raw[o + 4 * c:o + 5 * c],
        _ints(7, [int(x) for x in frame.evader_captured.tolist()]),
    ))  # fmt: skip
    out = _head(episode_id, frame, p, e)
    bv = np.asarray(frame.bv)
    if bv.size and int(bv.min()) >= 0 and int(bv.max()) < 0x80:
        body = bv.astype(np.uint8).tobytes()
        out.append(b"\x32" + _varint(len(body)) + body)
    else:
        out.append(_packed_varints(6, [v if v >= 0 else v + (1 << 64) for v in bv.tolist()]))
    return b"".join(out + _tail(frame))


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

    def upb_step(episode_id: int, f: Any) -> bytes:
        log.out.clear()  # (the writer's episode id is 7)
        ew._encode(f, None, None, None, None)
        return log.out[0]

    candidates = {"upb (the writer's path)": upb_step, "hand, per-field lists": encode_step,
                  "hand, vectorized": encode_step_vec}  # fmt: skip
    for name, fn in list(candidates.items())[1:]:
        differ = sum(upb_step(7, f) != fn(7, f) for f in frames)
        print(f"{name}: {len(frames)} fixture frames, {differ} with different bytes")
    times: dict[str, list[float]] = {name: [] for name in candidates}
    for _ in range(15):
        for name, fn in candidates.items():
            t = time.perf_counter()
            for f in frames:
                fn(7, f)
            times[name].append((time.perf_counter() - t) / len(frames) * 1e6)
    for name, ts in times.items():
        print(f"{name}: median {statistics.median(ts):.1f} us/frame "
              f"({min(ts):.1f}-{max(ts):.1f})")  # fmt: skip
    print(f"load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
