"""`pepcrl-tools report` end to end on small synthetic runs written in the real log format."""

from __future__ import annotations

import math
import re
import tempfile
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal
from typer.testing import CliRunner, Result

from analysis.load import cache_key, load_episodes
from pepcrl_tools.cli.main import app
from pepcrl_tools.testing.runs import SyntheticRun, write_run
from recorders import LogError, open_run, scan_file

GRID = Path(__file__).resolve().parents[1] / "maps" / "grid3x3.net.xml"
runner = CliRunner()


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("runs")
    out = {
        "pepcrl": write_run(
            root / "all" / "pepcrl",
            GRID,
            SyntheticRun(
                algo="pepcrl",
                map_name="grid3x3",
                scenario="P6-E3",
                episodes=8,
                seed=1,
                attention=True,
            ),
        ),
        "greedy": write_run(
            root / "all" / "greedy",
            GRID,
            SyntheticRun(algo="greedy", map_name="grid3x3", scenario="P6-E3", episodes=6, seed=2),
        ),
        "train": write_run(
            root / "train",
            GRID,
            SyntheticRun(
                algo="pepcrl",
                map_name="grid3x3",
                scenario="P6-E3",
                kind="test",
                episodes=2,
                epochs=4,
                pn_updates=3,
                seed=3,
            ),
        ),
    }
    out["all"] = root / "all"
    return out


def cli(*args: str | Path) -> Result:
    return runner.invoke(app, ["report", *map(str, args)])


def test_report_table_shows_five_metrics_with_ci_and_counts(runs, tmp_path) -> None:  # type: ignore[no-untyped-def]
    res = cli(runs["all"], "--cache", tmp_path)
    assert res.exit_code == 0, res.output
    for metric in ("AR", "SDR", "ATS", "SDTS", "SR"):
        assert metric in res.output
    assert "95% CI" in res.output
    res = cli(runs["all"], "--format", "csv", "--cache", tmp_path)
    table = pl.read_csv(res.output.encode())
    assert table.columns == [
        "algo",
        "map_name",
        "scenario",
        "setting",
        "metric",
        "value",
        "ci_low",
        "ci_high",
        "n",
    ]
    assert table.height == 10
    assert table.filter(pl.col("algo") == "pepcrl")["n"].to_list() == [8] * 5
    assert table["ci_low"].is_not_null().all() and (table["ci_low"] <= table["value"]).all()


def test_md_csv_parquet_hold_the_same_numbers(runs, tmp_path) -> None:  # type: ignore[no-untyped-def]
    for fmt in ("md", "csv", "parquet"):
        res = cli(
            runs["all"],
            "--format",
            fmt,
            "--out",
            tmp_path / fmt,
            "--paper",
            "--cache",
            tmp_path / "cache",
        )
        assert res.exit_code == 0, res.output
    exact = pl.read_parquet(tmp_path / "parquet" / "report.parquet")
    csv = pl.read_csv(tmp_path / "csv" / "report.csv", schema=exact.schema)
    assert_frame_equal(csv, exact)
    lines = (tmp_path / "md" / "report.md").read_text().splitlines()[2:]
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in lines]
    assert len(cells) == exact.height
    for row, want in zip(cells, exact.iter_rows(), strict=True):
        assert row[:4] == list(want[:4])
        for got, value in zip(row[4:], want[4:], strict=True):
            if value is None:
                assert got == "-"
            elif isinstance(value, float):
                assert got == f"{value:.4f}"
            else:
                assert got == str(value)


def test_ar_and_sr_match_a_hand_computation_from_the_reader(runs, tmp_path) -> None:  # type: ignore[no-untyped-def]
    res = cli(runs["pepcrl"], "--format", "csv", "--cache", tmp_path)
    table = pl.read_csv(res.output.encode())
    run = open_run(runs["pepcrl"])
    per_episode, successes = [], []
    for ref in run.episodes:
        data = run.load_episode(ref)
        steps, n = data.pursuer_reward.shape[0] - 1, data.pursuer_reward.shape[1]
        assert steps == ref.steps
        # the per-step arrays and the summary agree (float32 sums)
        np.testing.assert_allclose(
            data.pursuer_reward.sum(axis=0), ref.reward_per_agent, rtol=1e-5, atol=1e-5
        )
        per_episode.append(float(np.sum(ref.reward_per_agent, dtype=np.float64)) / (steps * n))
        successes.append(bool(data.evader_captured[-1].all()))
        assert successes[-1] == ref.success
    ar = table.filter(pl.col("metric") == "AR")["value"][0]
    sr = table.filter(pl.col("metric") == "SR")["value"][0]
    hand_ar = math.fsum(per_episode) / len(per_episode)
    # Polars' grouped mean may sum in another order than fsum: allow a few ulp, no more.
    assert abs(ar - hand_ar) <= 4 * math.ulp(hand_ar), (ar, hand_ar)
    assert f"{ar:.12g}" == f"{hand_ar:.12g}"
    assert sr == sum(successes) / len(successes)  # a count over n: exact


def test_paper_figures_beside_ours(runs, tmp_path) -> None:  # type: ignore[no-untyped-def]
    res = cli(runs["all"], "--paper", "--format", "csv", "--cache", tmp_path)
    table = pl.read_csv(res.output.encode())
    sr = table.filter((pl.col("algo") == "pepcrl") & (pl.col("metric") == "SR"))
    assert sr["map_name"][0] == "grid3x3" and sr["scenario"][0] == "P6-E3"
    assert sr["paper"][0] == 0.62
    assert table.filter(pl.col("algo") == "greedy")["paper"].is_null().all()
    res = runner.invoke(
        app,
        ["report", str(runs["all"]), "--paper", "--cache", str(tmp_path)],
        env={"COLUMNS": "160"},
    )
    line = next(ln for ln in res.output.splitlines() if "pepcrl" in ln and " SR " in ln)
    assert re.search(r"0\.62\d*\s*│\s*$", line), line


def test_plots_are_written(runs, tmp_path) -> None:  # type: ignore[no-untyped-def]
    res = cli(runs["all"], runs["train"], "--plots", tmp_path / "png", "--cache", tmp_path)
    assert res.exit_code == 0, res.output
    for name in ("training_curves", "pn_loss", "case_study", "congestion"):
        path = tmp_path / "png" / f"{name}.png"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert path.stat().st_size > 10_000
    shares = pl.read_csv(tmp_path / "png" / "congestion.csv")
    assert shares["algo"].to_list() == ["greedy", "pepcrl"]
    assert shares["network_share"].is_between(0, 1).all()


def _damaged(data: bytes, how: str) -> bytes:
    """Damage that the reader reports: bad magic (the whole file), or zeroed bytes inside a
    chunk (the first offset, in 1 KiB steps from the middle, at which ``scan_file`` finds
    a damaged chunk that cost an episode)."""
    if how == "magic":
        return b"\0" * 8 + data[8:]
    probe = Path(tempfile.mkdtemp()) / "probe.mcap"
    for mid in range(len(data) // 2, len(data) - 64, 1024):
        bad = bytearray(data)
        bad[mid : mid + 64] = bytes(64)
        probe.write_bytes(bytes(bad))
        try:
            info = scan_file(probe)
        except LogError:
            continue
        if any(d.episodes for d in info.damaged):
            return bytes(bad)
    raise AssertionError("no damage found that the reader reports")


@pytest.mark.parametrize("how", ["magic", "chunk"])
def test_corrupt_file_is_named_and_good_episodes_still_reported(tmp_path, how) -> None:  # type: ignore[no-untyped-def]
    # a run folder of three files (each written as its own run, then gathered)
    run = write_run(
        tmp_path / "run",
        GRID,
        SyntheticRun(algo="greedy", map_name="grid3x3", scenario="P6-E3", episodes=3, seed=4),
    )
    for part in (1, 2):
        other = write_run(
            tmp_path / f"other{part}",
            GRID,
            SyntheticRun(
                algo="greedy", map_name="grid3x3", scenario="P6-E3", episodes=3, seed=4 + part
            ),
        )
        (other / "part-00000.mcap").rename(run / f"part-{part:05d}.mcap")
    files = sorted(run.glob("*.mcap"))
    assert len(files) == 3
    bad = files[1]
    bad.write_bytes(_damaged(bad.read_bytes(), how))
    good = sum(len(open_run(f).episodes) for f in files if f != bad)
    assert good == 6
    if how == "chunk":  # one damaged chunk costs its episode, not the file
        kept = len(open_run(bad).episodes)
        assert 1 <= kept < 3
        good += kept
    res = cli(run, "--format", "csv", "--cache", tmp_path / "cache")
    assert res.exit_code == 0, res.output
    warning = next(line for line in res.output.splitlines() if line.startswith("warning:"))
    assert bad.name in warning
    table = pl.read_csv(res.output[res.output.index("algo,") :].encode())
    assert table["n"][0] == good


def test_no_eval_episodes_exits_2_with_one_line(runs, tmp_path) -> None:  # type: ignore[no-untyped-def]
    res = cli(runs["train"], "--cache", tmp_path)
    assert res.exit_code == 2
    msg = res.output.strip()
    assert len(msg.splitlines()) == 1
    assert "no complete 'eval' episodes" in msg and "--kind test" in msg
    assert cli(runs["train"], "--kind", "test", "--cache", tmp_path).exit_code == 0


def test_bad_format_exits_2(runs, tmp_path) -> None:  # type: ignore[no-untyped-def]
    assert cli(runs["all"], "--format", "xlsx").exit_code == 2
    assert cli(runs["all"], "--format", "parquet").exit_code == 2


def test_second_load_comes_from_the_cache_and_matches(runs, tmp_path) -> None:  # type: ignore[no-untyped-def]
    first = load_episodes([runs["all"]], cache_dir=tmp_path)
    assert first.cache_hits == 0
    second = load_episodes([runs["all"]], cache_dir=tmp_path)
    assert second.cache_hits == len(second.files) == len(first.files)
    key = ["run_id", "episode_id"]
    assert_frame_equal(first.episodes.collect().sort(key), second.episodes.collect().sort(key))
    fresh = load_episodes([runs["all"]], use_cache=False).episodes.collect().sort(key)
    assert_frame_equal(fresh, second.episodes.collect().sort(key))


def test_cache_key_changes_with_content(tmp_path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "x.mcap"
    f.write_bytes(b"a" * 100)
    k1 = cache_key(f)
    f.write_bytes(b"a" * 99 + b"b")
    assert cache_key(f) != k1
    big = tmp_path / "big.mcap"
    big.write_bytes(b"\0" * (3 << 20))
    k2 = cache_key(big)
    with big.open("ab") as fh:
        fh.write(b"more")
    assert cache_key(big) != k2


def test_bench_report_times_first_and_cached(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from pepcrl_tools.bench.report import run as bench_run

    r = bench_run(episodes=8, runs_per_algo=1, max_steps=10, work_dir=tmp_path)
    assert r.episodes == 8 and r.files == 4 and r.cache_hits == 4
    assert r.first_seconds > 0 and r.cached_seconds > 0


def test_training_curves_average_runs_not_test_episodes() -> None:
    from analysis.plots import training_curve_frame

    # two runs, two test episodes per epoch each (their episode seeds all differ)
    eps = pl.LazyFrame(
        {
            "map_name": ["grid3x3"] * 4,
            "scenario": ["P6-E3"] * 4,
            "algo": ["pepcrl"] * 4,
            "run_id": ["a", "a", "b", "b"],
            "seed": [11, 12, 13, 14],
            "epoch": [0, 0, 0, 0],
            "reward_mean": [1.0, 3.0, 10.0, 20.0],
        }
    )
    row = training_curve_frame(eps).collect().row(0, named=True)
    assert row["seeds"] == 2
    assert (row["mean"], row["low"], row["high"]) == (8.5, 2.0, 15.0)


def test_one_runs_curve_carries_its_test_episodes_spread(tmp_path: Path) -> None:
    """One training run with several test episodes an epoch: the frame keeps their count
    and standard deviation, and the plot draws their 95 % band (session 16)."""
    from analysis.plots import training_curve_frame, training_curves

    eps = pl.LazyFrame(
        {
            "map_name": ["grid3x3"] * 6,
            "scenario": ["P6-E3"] * 6,
            "algo": ["b-mvp"] * 6,
            "run_id": ["a"] * 6,
            "seed": [1, 2, 3, 4, 5, 6],
            "epoch": [0, 0, 0, 1, 1, 1],
            "reward_mean": [1.0, 2.0, 3.0, 10.0, 10.0, 16.0],
        }
    )
    rows = training_curve_frame(eps).collect().rows(named=True)
    assert [(r["epoch"], r["seeds"], r["episodes"]) for r in rows] == [(0, 1, 3), (1, 1, 3)]
    assert rows[0]["mean"] == 2.0 and rows[0]["episode_sd"] == pytest.approx(1.0)
    assert rows[1]["episode_sd"] == pytest.approx(np.std([10.0, 10.0, 16.0], ddof=1))
    out = training_curves(training_curve_frame(eps).collect(), tmp_path / "c.png")
    assert out.stat().st_size > 1000


TINY = Path(__file__).resolve().parents[1] / "maps" / "tiny.net.xml"


def _rows(table: pl.DataFrame) -> list[tuple[str, str]]:
    sr = table.filter(pl.col("metric") == "SR").sort("map_name", "setting")
    return list(zip(sr["map_name"].to_list(), sr["setting"].to_list(), strict=True))


def test_two_networks_with_one_name_give_two_rows(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from analysis import report as rep
    from pepcrl_tools.sim import RoadNetwork

    for name, net in (("a", GRID), ("b", TINY)):
        write_run(tmp_path / "runs" / name, net, SyntheticRun(map_name="realmap", episodes=3))
    result = rep.build([tmp_path / "runs"], cache_dir=tmp_path / "cache")
    hashes = sorted(RoadNetwork.from_file(p).sha256[:8] for p in (GRID, TINY))
    assert [m for m, _ in _rows(result.table)] == [f"realmap [{h}]" for h in hashes]
    assert result.table.filter(pl.col("metric") == "SR")["n"].to_list() == [3, 3]
    assert any("share a name" in n and "realmap" in n for n in result.notes)


def test_two_background_counts_give_two_rows_and_say_so(tmp_path) -> None:  # type: ignore[no-untyped-def]
    for bg in (0, 300):
        spec = SyntheticRun(map_name="grid3x3", episodes=2, sim_fields=(("n_background", bg),))
        write_run(tmp_path / "runs" / f"bg{bg}", GRID, spec)
    res = cli(tmp_path / "runs", "--format", "csv", "--cache", tmp_path / "cache")
    assert res.exit_code == 0, res.output
    assert "note: rows differ in: n_background" in res.output
    csv = "\n".join(ln for ln in res.output.splitlines() if not ln.startswith("note:"))
    table = pl.read_csv(csv.encode())
    assert _rows(table) == [("grid3x3", "bg 0, swept"), ("grid3x3", "bg 300, swept")]


def test_any_other_differing_sim_field_is_named_in_the_rows(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from analysis import report as rep

    write_run(tmp_path / "runs" / "a", GRID, SyntheticRun(map_name="grid3x3", max_steps=40))
    write_run(tmp_path / "runs" / "b", GRID, SyntheticRun(
        map_name="grid3x3", max_steps=60, sim_fields=(("capture_rule", "point"),)))  # fmt: skip
    result = rep.build([tmp_path / "runs"], cache_dir=tmp_path / "cache")
    assert _rows(result.table) == [
        ("grid3x3", "bg ?, point, max_steps=60"),
        ("grid3x3", "bg ?, swept, max_steps=40"),
    ]
    assert "rows differ in: capture_rule, max_steps" in result.notes


def test_same_settings_pool_into_one_row(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from analysis import report as rep

    for name in ("a", "b"):
        write_run(
            tmp_path / "runs" / name,
            GRID,
            SyntheticRun(map_name="grid3x3", episodes=2, seed=ord(name)),
        )
    result = rep.build([tmp_path / "runs"], cache_dir=tmp_path / "cache")
    assert _rows(result.table) == [("grid3x3", "bg ?, swept")]
    assert result.table.filter(pl.col("metric") == "SR")["n"].to_list() == [4]
    assert not any("differ" in n for n in result.notes)


def test_a_row_that_pools_several_runs_names_them(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from analysis import report as rep

    # two seeds, and a third folder whose name clashes with the first's
    for seed, folder in enumerate(("seeds/s1", "seeds/s2", "other/s1")):
        write_run(tmp_path / folder, GRID, SyntheticRun(map_name="grid3x3", episodes=2, seed=seed))
    one = rep.build([tmp_path / "seeds" / "s1"], cache_dir=tmp_path / "cache")
    assert not any("pools" in n for n in one.notes)
    both = rep.build([tmp_path / "seeds"], cache_dir=tmp_path / "cache")
    assert [n for n in both.notes if "pools" in n] == [
        "greedy grid3x3 P3-E1 pools 2 runs (s1, s2); report them one at a time to compare them"
    ]
    clash = rep.build([tmp_path / "seeds", tmp_path / "other" / "s1"], cache_dir=tmp_path / "c")
    (note,) = [n for n in clash.notes if "pools" in n]
    assert "pools 3 runs" in note
    assert str((tmp_path / "other" / "s1").resolve()) in note and ", s2)" in note
