"""``bench record`` runs and reports sensible figures (synthetic frames: no SUMO, fast)."""

from __future__ import annotations

from typer.testing import CliRunner

from pepcrl_tools.bench.record import run
from pepcrl_tools.cli.main import app


def test_bench_record_figures_on_synthetic_frames() -> None:
    b = run(synthetic=True, episodes=2, max_steps=20, detail="full")  # (background xy)
    assert b.source == "synthetic" and b.frames == 2 * 21 and b.rows == 2 * 21 * 6
    assert b.plain_seconds > 0 and b.writer_seconds > 0 and b.bytes_per_step > 100
    assert b.reader_rows_per_s > 0
    assert [e.name for e in b.encodings] == ["protobuf", "raw", "json"]
    proto, raw, js = b.encodings
    assert js.bytes_per_step > proto.bytes_per_step  # JSON text is bigger than packed floats


def test_bench_record_command_prints_its_figures() -> None:
    result = CliRunner().invoke(
        app, ["bench", "record", "--synthetic", "--episodes", "1", "--max-steps", "10"]
    )
    assert result.exit_code == 0, result.output
    for words in ("overhead", "bytes per step", "pursuer-steps/s", "protobuf", "json"):
        assert words in result.output


def test_bench_record_codec_compares_both_writers_and_readers() -> None:
    b = run(synthetic=True, episodes=3, max_steps=30, encodings=False, codec=True, detail="full")
    f = b.codec
    assert f is not None and f.same_bytes  # our writer gives the mcap package's bytes
    assert f.messages > 3 * 31 and f.episodes == 3
    intact = f.recovery[0]
    assert intact.case == "intact" and intact.ours == intact.mcap_seeking == 3
    for row in f.recovery[1:]:  # damaged copies: never all episodes, ours never fewer
        assert row.ours < 3 and row.ours >= max(row.mcap_seeking, row.mcap_stream)
    assert len(f.hand_bg_us) == len(f.upb_bg_us) == 3


def test_pass_orders_balance_positions_and_neighbours() -> None:
    from collections import Counter

    from pepcrl_tools.bench.record import pass_orders

    kinds = ("plain", "same", "recorded")
    orders = [pass_orders(k, kinds) for k in range(6)]
    assert all(sorted(o) == sorted(kinds) for o in orders)
    for place in range(3):  # each pass twice in each place over two rounds of rotations
        assert Counter(o[place] for o in orders) == {k: 2 for k in kinds}
    follows = Counter((o[i], o[i + 1]) for o in orders for i in range(2))
    assert len(follows) == 6 and set(follows.values()) == {2}  # every ordered pair, twice
    assert [pass_orders(k, ("a", "b")) for k in range(4)] == [
        ("a", "b"), ("b", "a"), ("b", "a"), ("a", "b"),
    ]  # fmt: skip


def test_bench_record_splits_observing_from_writing_on_the_same_episodes() -> None:
    b = run(map_name="grid3x3", episodes=2, max_steps=12, detail="full", encodings=False)
    assert b.source == "world" and b.baseline_detail == "agents" and b.steps_match
    assert b.same_detail_seconds is not None and b.same_detail_seconds > 0
    assert len(b.episode_overheads_pct) == len(b.same_detail_overheads_pct) == 2
    same = b.same_detail_overhead_pct
    assert same == (b.recorded_seconds - b.same_detail_seconds) / b.same_detail_seconds * 100
    agents_only = run(map_name="grid3x3", episodes=1, max_steps=5, detail="agents",
                      encodings=False)  # fmt: skip
    assert agents_only.same_detail_seconds is None and agents_only.same_detail_median_pct is None
