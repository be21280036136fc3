"""Paired comparisons over shared episode seeds (``report --paired RUN``)."""

from __future__ import annotations

import math

import polars as pl
import pytest
from typer.testing import CliRunner

from analysis.paired import paired_table
from analysis.stats import t_critical
from pepcrl_tools.cli.main import app


def _eps(run: str, algo: str, seeds, rewards, steps, success) -> pl.DataFrame:
    n = len(seeds)
    return pl.DataFrame(
        {
            "file": [f"/x/{run}/part-00000.mcap"] * n, "algo": [algo] * n,
            "map_name": ["m"] * n, "scenario": ["P2-E1"] * n, "seed": seeds,
            "reward_mean": rewards, "steps": steps, "success": success, "step_limit": [800] * n,
        }
    )  # fmt: skip


def test_paired_differences_by_hand():
    ref = _eps("base", "random", [1, 2, 3, 9], [1.0, 2.0, 3.0, 50.0], [100, 800, 300, 5],
               [True, False, True, True])  # fmt: skip
    other = _eps("trained", "pepcrl", [3, 1, 2, 4], [4.0, 2.0, 4.0, 0.0], [200, 50, 400, 5],
                 [True, True, True, False])  # fmt: skip
    table = paired_table(pl.concat([ref, other]), "base")
    rows = {r["metric"]: r for r in table.iter_rows(named=True)}
    # seeds 1, 2, 3 are shared: ΔAR = (1, 2, 1); seed 9 and 4 are not paired
    d = [1.0, 2.0, 1.0]
    mean = sum(d) / 3
    sd = math.sqrt(sum((x - mean) ** 2 for x in d) / 2)
    half = t_critical(2) * sd / math.sqrt(3)
    assert rows["ΔAR"]["pairs"] == 3 and rows["ΔAR"]["vs"] == "random [base]"
    assert rows["ΔAR"]["mean"] == pytest.approx(mean)
    assert rows["ΔAR"]["ci_low"] == pytest.approx(mean - half)
    assert rows["ΔAR"]["ci_high"] == pytest.approx(mean + half)
    # ATS counts a failure at the step limit: seed 2 is 800 in the reference
    assert rows["ΔATS"]["mean"] == pytest.approx(((50 - 100) + (400 - 800) + (200 - 300)) / 3)
    assert rows["ΔSR"]["mean"] == pytest.approx(1 / 3)
    with pytest.raises(ValueError, match="not among the runs"):
        paired_table(pl.concat([ref, other]), "nope")


def test_report_paired_cli(tmp_path):
    runner = CliRunner()
    common = ["--map", "tiny", "--scenario", "P3-E1", "--episodes", "3", "--seed", "2",
              "--max-steps", "80"]  # fmt: skip
    for algo in ("greedy", "random"):
        res = runner.invoke(app, ["record", *common, "--algo", algo, "--out", str(tmp_path / algo)])
        assert res.exit_code == 0, res.output
    res = runner.invoke(
        app,
        ["report", str(tmp_path / "greedy"), str(tmp_path / "random"), "--paired", "random",
         "--format", "csv", "--no-cache"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    lines = res.output.strip().splitlines()
    assert lines[0] == "run,vs,metric,mean,ci_low,ci_high,pairs"
    assert all(ln.startswith("greedy [greedy],random [random],Δ") for ln in lines[1:])
    assert all(ln.endswith(",3") for ln in lines[1:])
    res = runner.invoke(app, ["report", str(tmp_path / "greedy"), "--paired", "random"])
    assert res.exit_code == 2 and "not among the runs" in res.output


def test_two_runs_of_one_name_are_told_apart_by_their_parent():
    from analysis.paired import run_names

    names = run_names(["/r/a/eval-x", "/r/b/eval-x", "/r/b/eval-y", "/q/a/eval-x"])
    assert names == {"/r/a/eval-x": "r/a/eval-x", "/q/a/eval-x": "q/a/eval-x",
                     "/r/b/eval-x": "b/eval-x", "/r/b/eval-y": "eval-y"}  # fmt: skip
    plain = _eps("a/s3", "pepcrl", [1, 2], [1.0, 2.0], [10, 20], [True, True])
    head = _eps("b/s3", "pepcrl", [1, 2], [2.0, 4.0], [10, 20], [True, True])
    table = paired_table(pl.concat([plain, head]), "a/s3")
    rows = {r["metric"]: r for r in table.iter_rows(named=True)}
    assert rows["ΔAR"]["run"] == "pepcrl [b/s3]" and rows["ΔAR"]["vs"] == "pepcrl [a/s3]"
    assert rows["ΔAR"]["mean"] == pytest.approx(1.5)


def test_paired_table_shows_the_run_names(tmp_path):
    # the labels "algo [run]" hold brackets, which rich would read as markup and drop
    import maps
    from pepcrl_tools.testing.runs import SyntheticRun, write_run

    for name, seed in (("base", 1), ("other", 2)):
        write_run(tmp_path / name, maps.net_path("tiny"), SyntheticRun(episodes=3, seed=seed))
    res = CliRunner().invoke(
        app, ["report", str(tmp_path / "other"), str(tmp_path / "base"), "--paired", "base",
              "--no-cache"], env={"COLUMNS": "160"},
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "[other]" in res.output and "[base]" in res.output
