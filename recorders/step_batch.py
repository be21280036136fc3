"""``Step`` messages of a batch of frames, encoded together with numpy (issue 17, item 3).

The episode writer holds up to ``batch_frames`` frames of one episode and encodes them
together. Every frame of an episode has the same N, M and lane count, so each field of
the batch is one (K, n) array, and the wire bytes of all K messages are built by a few
numpy operations per field instead of one protobuf message built from Python lists per
frame. The bytes are exactly those protobuf's serializer gives for the same frame
(``Step`` built from the writer's dicts, then ``SerializeToString``); a test holds every
fixture frame to that, and edge values (negative lanes, large lanes and counts, NaN,
captures, step 0) besides.

How: each message is a sequence of *segments* (a field's tag, length and payload, or
several fixed-size fields together), each with its own length per frame. A segment is
either fixed (a (K, w) byte matrix) or variable (the bytes of all K frames end to end,
with each frame's length). :class:`_Segments` places every segment's bytes at its
offset in one output buffer and cuts it into K messages.

Proto3 rules followed (as upb writes them): fields in field-number order; scalars equal
to zero (or false) are left out, a double by its bits; packed repeated fields are left
out when empty; a set submessage is always written; ``sint32`` is zig-zag; a negative
``int32`` is a ten-byte varint.
"""

from __future__ import annotations

import functools
import operator
import struct
from collections.abc import Sequence
from typing import Any

import numpy as np

from recorders.schema import MESSAGES, _varint, capture_messages, length_header

_U8 = np.uint8
_F64 = struct.Struct("<d")


def _varint_lengths(v: np.ndarray) -> np.ndarray:
    """Bytes of each uint64 value as a varint."""
    n = np.ones(v.shape, np.int64)
    for bits in range(7, 64, 7):
        above = v >= np.uint64(1 << bits)
        if not above.any():
            break
        n += above
    return n


def _groups(v: np.ndarray, width: int) -> np.ndarray:
    """(len(v), width) varint bytes of each value, every group but the last marked
    'more' (a value's bytes past its own length are cut by the caller)."""
    shifts = np.arange(width, dtype=np.uint64) * np.uint64(7)
    out = (v[:, None] >> shifts[None, :]) & np.uint64(0x7F)
    out[:, :-1] |= np.uint64(0x80)
    return out.astype(_U8)


def _varints(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the varint bytes of every uint64 value, end to end; each value's byte count)."""
    v = np.ascontiguousarray(v, np.uint64).ravel()
    n = _varint_lengths(v)
    width = int(n.max()) if n.size else 1
    if width == 1:
        return v.astype(_U8), n
    out = _groups(v, width)
    last = np.arange(width)[None, :] == (n[:, None] - 1)
    out[last] &= 0x7F  # (a shorter value's last byte has no 'more' bit)
    return out[np.arange(width)[None, :] < n[:, None]], n


def _varint_matrix(v: np.ndarray) -> np.ndarray | None:
    """(K, w) varint bytes of K values that all take w bytes; None if they differ."""
    v = np.asarray(v).astype(np.uint64)
    n = _varint_lengths(v)
    if not n.size or int(n.min()) != int(n.max()):
        return None
    return _groups(v, int(n[0]))


def _zigzag(a: np.ndarray) -> np.ndarray:
    """sint32 values as their zig-zag varint values."""
    a = np.asarray(a, np.int64)
    return ((a << 1) ^ (a >> 63)).astype(np.uint64)


def _ramp(n: np.ndarray) -> np.ndarray:
    """0..n[0]-1, 0..n[1]-1, ... end to end."""
    total = int(n.sum())
    if total == 0:
        return np.zeros(0, np.int64)
    return np.arange(total) - np.repeat(np.cumsum(n) - n, n)


_Segment = tuple[np.ndarray | None, np.ndarray | None, np.ndarray]
"""(a fixed (K, w) byte matrix, or None; else the bytes end to end; lengths per message)."""


class _Segments:
    """The segments of K messages (or of K submessages), in wire order."""

    def __init__(self, k: int) -> None:
        self.k = k
        self.items: list[_Segment] = []

    def fixed(self, mat: np.ndarray) -> None:
        if not mat.shape[1]:
            return
        if self.items and self.items[-1][0] is not None:  # one block with the last one
            last = self.items[-1][0]
            assert last is not None
            mat = np.concatenate([last, mat], axis=1)
            self.items.pop()
        self.items.append((mat, None, np.full(self.k, mat.shape[1], np.int64)))

    def var(self, data: np.ndarray, lengths: np.ndarray) -> None:
        self.items.append((None, data, lengths))

    def lengths(self) -> np.ndarray:
        return np.sum([n for _, _, n in self.items], axis=0)

    def tagged(self, tag: int, data: np.ndarray | None, payload: np.ndarray) -> None:
        """A length-delimited field per message: ``tag``, varint(payload), then ``data``
        (the payloads end to end; None: the payload segments follow separately)."""
        head = _varint_matrix(payload)
        if head is not None:  # the usual case: every length has as many varint bytes
            mat = np.empty((self.k, 1 + head.shape[1]), _U8)
            mat[:, 0] = tag
            mat[:, 1:] = head
            self.fixed(mat)
            if data is not None:
                self.var(data, payload)
            return
        head, hn = _varints(payload)
        lengths = 1 + hn + (payload if data is not None else 0)
        body = np.empty(int(lengths.sum()), _U8)
        starts = np.cumsum(lengths) - lengths
        body[starts] = tag
        body[np.repeat(starts + 1, hn) + _ramp(hn)] = head
        if data is not None:
            body[np.repeat(starts + 1 + hn, payload) + _ramp(payload)] = data
        self.var(body, lengths)

    def packed_varints(self, number: int, values: np.ndarray) -> None:
        """A packed repeated varint field from (K, n) uint64 values, n >= 1."""
        data, n = _varints(values)
        self.tagged(number << 3 | 2, data, n.reshape(self.k, -1).sum(axis=1))

    def message(self, number: int, sub: _Segments) -> None:
        """A submessage field (always written, as a set submessage is)."""
        self.tagged(number << 3 | 2, None, sub.lengths())
        self.items.extend(sub.items)

    def join(self) -> list[bytes]:
        lengths = np.stack([n for _, _, n in self.items], axis=1)  # (K, S)
        total = lengths.sum(axis=1)
        frame_start = np.cumsum(total) - total
        seg_start = frame_start[:, None] + np.cumsum(lengths, axis=1) - lengths
        out = np.empty(int(total.sum()), _U8)
        for s, (mat, data, n) in enumerate(self.items):
            if mat is not None:
                out[seg_start[:, s, None] + np.arange(mat.shape[1])[None, :]] = mat
            elif data is not None and data.size:
                out[np.repeat(seg_start[:, s], n) + _ramp(n)] = data
        buf = out.tobytes()
        starts = frame_start.tolist()
        return [buf[a : a + t] for a, t in zip(starts, total.tolist(), strict=True)]


@functools.lru_cache(maxsize=64)
def _block_layout(fields: tuple[tuple[int, str, int], ...]) -> tuple[np.ndarray, tuple[int, ...]]:
    """The byte template (every tag and length in place) of a block of packed fields
    (number, 'f' or 'b', values per message), and where each field's payload starts."""
    template = bytearray()
    starts = []
    for number, kind, n in fields:
        size = 4 * n if kind == "f" else n
        template += length_header(number, size)
        starts.append(len(template))
        template += bytes(size)
    return np.frombuffer(bytes(template), _U8), tuple(starts)


def _packed_block(k: int, fields: Sequence[tuple[int, str, np.ndarray]]) -> np.ndarray:
    """(K, w) bytes of packed fields of the same size in every message, with their tags
    and lengths: ('f', (K, n) float32) or ('b', (K, n) varint values all below 0x80).
    An empty packed field is left out."""
    fields = [f for f in fields if f[2].shape[1]]
    template, starts = _block_layout(tuple((num, kind, a.shape[1]) for num, kind, a in fields))
    out = np.empty((k, template.size), _U8)
    out[:] = template
    for (_, kind, arr), at in zip(fields, starts, strict=True):
        if kind == "f":
            n = 4 * arr.shape[1]
            out[:, at : at + n] = np.ascontiguousarray(arr, "<f4").view(_U8)
        else:
            out[:, at : at + arr.shape[1]] = arr
    return out


def _side(k: int, fields: Sequence[tuple[int, str, np.ndarray]]) -> _Segments:
    """A Pursuers/Evaders submessage's fields in order: ('f', floats), ('z', sint32) or
    ('v', bool/uint values); runs of fixed-size ones become one block."""
    sub = _Segments(k)
    run: list[tuple[int, str, np.ndarray]] = []
    for number, kind, arr in fields:
        vals = _zigzag(arr) if kind == "z" else arr
        if kind == "f" or not vals.size or int(vals.max()) < 0x80:
            run.append((number, "f" if kind == "f" else "b", vals))
            continue
        sub.fixed(_packed_block(k, run))
        run = []
        sub.packed_varints(number, np.asarray(vals, np.uint64))
    sub.fixed(_packed_block(k, run))
    return sub


def _python_parts(frames: Sequence[Any], episode_id: int) -> tuple[np.ndarray, ...]:
    """The few scalar fields, and captures, per message: small, built in Python."""
    ep = _T_EPISODE + _varint(episode_id) if episode_id else b""
    heads, tails = [], []
    for f in frames:
        step, t = int(f.step), _F64.pack(float(f.sim_time))
        head = ep
        if step:
            head += _T_STEP + _varint(step)
        if t != _ZERO_F64:
            head += _T_SIM_TIME + t
        heads.append(head)
        tail = b""
        if f.captures:  # (most frames have none: no call for them)
            for msg in capture_messages(f.captures):
                body = msg.SerializeToString()
                tail += _T_CAPTURES + _varint(len(body)) + body
        if f.teleports:
            tail += _T_TELEPORTS + _varint(int(f.teleports))
        if f.agent_teleports:
            tail += _T_AGENT_TELEPORTS + _varint(int(f.agent_teleports))
        if f.terminated:
            tail += _T_TERMINATED + b"\x01"
        if f.truncated:
            tail += _T_TRUNCATED + b"\x01"
        tails.append(tail)
    out = []
    for parts in (heads, tails):
        out.append(np.frombuffer(b"".join(parts), _U8))
        out.append(np.fromiter(map(len, parts), np.int64, len(parts)))
    return tuple(out)


_ZERO_F64 = _F64.pack(0.0)

WRITE_ORDER = {
    "Step": ("episode_id", "step", "sim_time", "pursuers", "evaders", "bv", "captures",
             "teleports", "agent_teleports", "terminated", "truncated"),
    "Pursuers": ("lane", "pos", "x", "y", "speed", "angle", "action", "reward", "target",
                 "distance"),
    "Evaders": ("lane", "pos", "x", "y", "speed", "angle", "captured"),
}  # fmt: skip
"""The fields in the order this module writes them: every field of each message, in
field-number order, as protobuf writes them (a test holds the schema to it)."""
_NUM = {m: {f.name: f.number for f in MESSAGES[m].DESCRIPTOR.fields} for m in WRITE_ORDER}


def _tag(field: str, wire: int) -> bytes:
    return _varint(_NUM["Step"][field] << 3 | wire)


_T_EPISODE, _T_STEP, _T_TELEPORTS, _T_AGENT_TELEPORTS, _T_TERMINATED, _T_TRUNCATED = (
    _tag(f, 0) for f in ("episode_id", "step", "teleports", "agent_teleports", "terminated",
                         "truncated")
)  # fmt: skip
_T_SIM_TIME, _T_CAPTURES = _tag("sim_time", 1), _tag("captures", 2)


_MIN_BATCH = 32
"""Fewer frames than this go through protobuf one by one (the same bytes, cheaper)."""

_FLOATS = (
    "pursuer_pos", "pursuer_xy", "pursuer_speed", "pursuer_angle", "pursuer_reward",
    "pursuer_distance", "evader_pos", "evader_xy", "evader_speed", "evader_angle",
)  # fmt: skip
_INTS = ("pursuer_lane", "pursuer_action", "pursuer_target", "evader_lane", "evader_captured")


def _columns(frames: Sequence[Any], names: Sequence[str], dtype: Any) -> np.ndarray:
    """(K, total) array: each frame's fields ``names``, flattened, side by side (a field's
    K arrays joined at once: about 0.2 us an array, a third of stacking them)."""
    k = len(frames)
    parts = [np.concatenate(list(map(operator.attrgetter(n), frames))) for n in names]
    cols = [p.reshape(k, -1) for p in parts]
    out = cols[0] if len(cols) == 1 else np.concatenate(cols, axis=1)
    return out.astype(dtype, copy=False)


def encode_steps(frames: Sequence[Any], episode_id: int) -> list[bytes]:
    """The serialized ``Step`` message of each frame; all frames of one episode (the
    same N, M and lane count). Batches of fewer than ``_MIN_BATCH`` frames go through
    protobuf frame by frame: the batch's fixed cost is more than that."""
    if len(frames) < _MIN_BATCH:
        return [reference_step(f, episode_id) for f in frames]
    return encode_batch(frames, episode_id)


def encode_batch(frames: Sequence[Any], episode_id: int) -> list[bytes]:
    """:func:`encode_steps` by numpy, for any number of frames."""
    k = len(frames)
    if k == 0:
        return []
    n = frames[0].pursuer_lane.shape[0]
    m = frames[0].evader_lane.shape[0]
    fl = _columns(frames, _FLOATS, np.float32)
    cut = np.cumsum([0, n, 2 * n, n, n, n, n, m, 2 * m, m, m])
    p_pos, p_xy, p_speed, p_angle, p_reward, p_dist, e_pos, e_xy, e_speed, e_angle = (
        fl[:, a:b] for a, b in zip(cut[:-1], cut[1:], strict=True)
    )
    it = _columns(frames, _INTS, np.int64)
    cut = np.cumsum([0, n, n, n, m, m])
    p_lane, p_action, p_target, e_lane, e_captured = (
        it[:, a:b] for a, b in zip(cut[:-1], cut[1:], strict=True)
    )
    p, e = _NUM["Pursuers"], _NUM["Evaders"]
    pursuers = _side(k, [
        (p["lane"], "z", p_lane), (p["pos"], "f", p_pos), (p["x"], "f", p_xy[:, 0::2]),
        (p["y"], "f", p_xy[:, 1::2]), (p["speed"], "f", p_speed), (p["angle"], "f", p_angle),
        (p["action"], "z", p_action), (p["reward"], "f", p_reward),
        (p["target"], "z", p_target), (p["distance"], "f", p_dist),
    ])  # fmt: skip
    evaders = _side(k, [
        (e["lane"], "z", e_lane), (e["pos"], "f", e_pos), (e["x"], "f", e_xy[:, 0::2]),
        (e["y"], "f", e_xy[:, 1::2]), (e["speed"], "f", e_speed), (e["angle"], "f", e_angle),
        (e["captured"], "v", (e_captured != 0).astype(np.uint64)),
    ])  # fmt: skip
    head, head_n, tail, tail_n = _python_parts(frames, episode_id)
    msg = _Segments(k)
    msg.var(head, head_n)
    msg.message(_NUM["Step"]["pursuers"], pursuers)
    msg.message(_NUM["Step"]["evaders"], evaders)
    bv = _columns(frames, ("bv",), np.int64)
    if bv.shape[1]:  # (int32: a negative is ten bytes)
        msg.packed_varints(_NUM["Step"]["bv"], bv.astype(np.uint64))
    msg.var(tail, tail_n)
    return msg.join()


def reference_step(frame: Any, episode_id: int) -> bytes:
    """The same message through protobuf (the writer's former path), for tests."""
    pxy = np.asarray(frame.pursuer_xy, np.float32).reshape(-1, 2).T.tolist()
    exy = np.asarray(frame.evader_xy, np.float32).reshape(-1, 2).T.tolist()
    fields: dict[str, Any] = {
        "episode_id": episode_id,
        "step": int(frame.step),
        "sim_time": float(frame.sim_time),
        "pursuers": {
            "lane": frame.pursuer_lane.tolist(),
            "pos": frame.pursuer_pos.tolist(),
            "x": pxy[0],
            "y": pxy[1],
            "speed": frame.pursuer_speed.tolist(),
            "angle": frame.pursuer_angle.tolist(),
            "action": frame.pursuer_action.tolist(),
            "reward": frame.pursuer_reward.tolist(),
            "target": frame.pursuer_target.tolist(),
            "distance": frame.pursuer_distance.tolist(),
        },
        "evaders": {
            "lane": frame.evader_lane.tolist(),
            "pos": frame.evader_pos.tolist(),
            "x": exy[0],
            "y": exy[1],
            "speed": frame.evader_speed.tolist(),
            "angle": frame.evader_angle.tolist(),
            "captured": frame.evader_captured.tolist(),
        },
        "bv": frame.bv.tolist(),
        "teleports": int(frame.teleports),
        "agent_teleports": int(frame.agent_teleports),
        "terminated": bool(frame.terminated),
        "truncated": bool(frame.truncated),
    }
    if frame.captures:
        fields["captures"] = capture_messages(frame.captures)
    return MESSAGES["Step"](**fields).SerializeToString()
