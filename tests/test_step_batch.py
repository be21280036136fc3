"""The batch ``Step`` encoder gives the bytes protobuf gives, frame for frame.

``recorders.step_batch.encode_steps`` replaces building one protobuf message per frame
in the episode writer. Held to ``reference_step`` (the message built by protobuf from
the writer's former dicts, then serialized) on every frame of the committed fixture,
and on made-up batches with the values where a hand encoder goes wrong: lanes of one,
two and three varint bytes in the same batch, -1 (a zig-zag 1) and large negatives,
BV_t above 127 and negative (a ten-byte int32), NaN and -0.0, captures with several
capturers, step 0 and sim_time 0 (left out), teleports and both end flags.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pepcrl_tools.sim.types import Capture, StepFrame
from recorders.schema import MESSAGES
from recorders.step_batch import _MIN_BATCH, encode_batch, encode_steps, reference_step


def _frame(rng: np.random.Generator, n: int, m: int, lanes: int, step: int, big: bool) -> StepFrame:
    hi = 70_000 if big else 40
    f32 = np.float32
    dist = rng.uniform(0, 900, n).astype(f32)
    dist[rng.random(n) < 0.3] = np.nan
    speed = rng.uniform(0, 15, n).astype(f32)
    speed[0] = -0.0
    bv = rng.integers(0, 300 if big else 20, lanes).astype(np.int16)
    if big:
        bv[0] = -1  # (never from the world, which clips at 0: the encoder must not care)
    captures: tuple[Capture, ...] = ()
    if rng.random() < 0.3:
        captures = tuple(
            Capture(step=step, evader=int(e), capturers=tuple(int(x) for x in range(n)[: 1 + e]))
            for e in rng.choice(m, size=min(m, 2), replace=False)
        )
    return StepFrame(
        step=step,
        sim_time=0.0 if step == 0 else float(rng.uniform(0, 1e4)),
        pursuer_lane=rng.integers(-1 if big else 0, hi, n).astype(np.int32),
        pursuer_pos=rng.uniform(0, 500, n).astype(f32),
        pursuer_xy=rng.uniform(-100, 3000, (n, 2)).astype(f32),
        pursuer_speed=speed,
        pursuer_angle=rng.uniform(0, 360, n).astype(f32),
        pursuer_action=rng.integers(-1, 3, n).astype(np.int8),
        pursuer_reward=rng.normal(0, 10, n).astype(f32),
        pursuer_target=rng.integers(-1, m, n).astype(np.int8),
        pursuer_distance=dist,
        evader_lane=rng.integers(-(hi // 2) if big else 0, hi, m).astype(np.int32),
        evader_pos=rng.uniform(0, 500, m).astype(f32),
        evader_xy=rng.uniform(0, 3000, (m, 2)).astype(f32),
        evader_speed=rng.uniform(0, 15, m).astype(f32),
        evader_angle=rng.uniform(0, 360, m).astype(f32),
        evader_captured=rng.random(m) < 0.5,
        bv=bv,
        captures=captures,
        teleports=int(rng.integers(0, 3)) * (300 if big else 1),
        agent_teleports=int(rng.integers(0, 2)),
        terminated=bool(rng.random() < 0.2),
        truncated=bool(rng.random() < 0.2),
    )


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 9),
    m=st.integers(1, 6),
    lanes=st.integers(1, 300),
    k=st.integers(1, 2 * _MIN_BATCH + 3),
    big=st.booleans(),
    episode_id=st.sampled_from([0, 1, 127, 128, 70_000]),
)
def test_batches_of_made_up_frames_give_protobufs_bytes(
    seed: int, n: int, m: int, lanes: int, k: int, big: bool, episode_id: int
) -> None:
    rng = np.random.default_rng(seed)
    first = int(rng.integers(0, 3))  # (step 0 left out of the wire)
    frames = [_frame(rng, n, m, lanes, first + i, big) for i in range(k)]
    got = encode_batch(frames, episode_id)
    assert len(got) == k
    assert encode_steps(frames, episode_id) == got  # (protobuf's below _MIN_BATCH frames)
    for i, (frame, data) in enumerate(zip(frames, got, strict=True)):
        assert data == reference_step(frame, episode_id), f"frame {i} of {k}"


def test_a_decoded_batch_message_holds_the_frame() -> None:
    """Not only the same bytes as protobuf: the bytes mean the frame (a check on the
    reference itself)."""
    rng = np.random.default_rng(4)
    frames = [_frame(rng, 6, 3, 48, i, True) for i in range(5)]
    msg = MESSAGES["Step"].FromString(encode_batch(frames, 9)[3])
    f = frames[3]
    assert msg.episode_id == 9 and msg.step == 3
    assert list(msg.pursuers.lane) == f.pursuer_lane.tolist()
    assert list(msg.evaders.lane) == f.evader_lane.tolist()
    assert list(msg.bv) == f.bv.tolist()
    assert np.array_equal(np.array(msg.pursuers.y, np.float32), f.pursuer_xy[:, 1])
    assert list(msg.evaders.captured) == f.evader_captured.tolist()
    assert msg.terminated == f.terminated and msg.teleports == f.teleports


def test_the_write_order_is_every_field_in_field_number_order() -> None:
    """The encoder writes the fields of WRITE_ORDER in that order, and protobuf writes
    them by field number: a schema that adds or renumbers a field fails here first."""
    from recorders.step_batch import WRITE_ORDER

    for name, order in WRITE_ORDER.items():
        fields = MESSAGES[name].DESCRIPTOR.fields
        assert set(order) == {f.name for f in fields}, name
        numbers = {f.name: f.number for f in fields}
        assert [numbers[f] for f in order] == sorted(numbers.values()), name


def test_no_frames_no_messages() -> None:
    assert encode_steps([], 0) == [] == encode_batch([], 0)
    assert _MIN_BATCH > 1


def test_every_fixture_frame_gives_protobufs_bytes() -> None:
    pytest.importorskip("libsumo")
    import framefix

    for k, spec in enumerate(framefix.EPISODES):
        frames, _ = framefix.play(*spec)
        for start in range(0, len(frames), 64):  # (the writer's default batch)
            batch = frames[start : start + 64]
            for i, data in enumerate(encode_batch(batch, k)):
                assert data == reference_step(batch[i], k), f"{spec}: frame {start + i}"


def test_length_delimited_fields_with_lengths_of_mixed_varint_widths() -> None:
    """The slow path of a field whose lengths take different varint widths in one batch
    (here 1, 2 and 3 bytes), against the wire format written by hand."""
    from recorders.schema import _varint
    from recorders.step_batch import _Segments

    payloads = [b"x" * 5, b"y" * 200, b"z" * 20_000, b""]
    seg = _Segments(len(payloads))
    data = np.frombuffer(b"".join(payloads), np.uint8)
    seg.tagged(0x22, data, np.array([len(p) for p in payloads], np.int64))
    want = [b"\x22" + _varint(len(p)) + p for p in payloads]
    assert seg.join() == want
