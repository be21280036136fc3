"""``bench env --ceiling``: the world's libsumo calls besides ``simulationStep()``, timed
and then restored, and the ratio they leave room for."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

pytest.importorskip("libsumo")

import libsumo  # noqa: E402

from pepcrl_tools.bench.ceiling import libsumo_calls  # noqa: E402
from pepcrl_tools.cli.main import app  # noqa: E402
from pepcrl_tools.sim import background, fastpath, observe  # noqa: E402


def _originals() -> tuple[object, ...]:
    lib = fastpath.library()
    return (
        libsumo.simulationStep,
        libsumo.vehicle.changeTarget,
        background._lane_vehicle_number,
        background._route_index,
        observe._lane_id,
        *((lib.lane_counts, lib.agents) if lib is not None else ()),
    )


@pytest.mark.parametrize("mode", ["off", "auto"])
def test_the_ceiling_times_the_worlds_calls_and_puts_libsumo_back(
    mode: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PEPCRL_FASTPATH", mode)
    before = _originals()
    c = libsumo_calls("tiny", steps=30, rounds=1, scenario="P3-E1")
    assert _originals() == before  # nothing left wrapped for whatever runs next
    # the lane counts of BV_t and the agents' state are read every step: through the
    # bindings one call per lane and five per agent, or one compiled loop each
    if fastpath.library() is None:
        assert c.calls_us["lane_vehicle_number"] > 0
        assert c.calls_us["vehicle.lane_id"] > 0
        assert c.calls_per_step > 10
    else:
        assert c.calls_us["compiled.lane_counts"] > 0
        assert c.calls_us["compiled.agents"] > 0
        assert "lane_vehicle_number" not in c.calls_us
        assert c.calls_per_step > 2
    assert "simulationStep" not in c.calls_us
    assert list(c.calls_us.values()) == sorted(c.calls_us.values(), reverse=True)
    assert c.sumo_us > 0 and c.python_us > 0
    # with the world's own Python taken out, SUMO's share rises, never above all of it
    assert 0 < c.ratio < c.ceiling < 1


def test_bench_env_prints_the_ceiling_column() -> None:
    result = CliRunner().invoke(
        app,
        ["bench", "env", "tiny", "--ceiling", "--rounds", "1", "--steps", "10"]
        + ["--detail", "agents"],
        env={"COLUMNS": "200"},
    )
    assert result.exit_code == 0, result.output
    assert "ceiling" in result.output and "libsumo besides the step" in result.output
    row = next(line for line in result.output.splitlines() if "│ tiny" in line)
    cells = [c.strip() for c in row.split("│") if c.strip()]
    ratio, outside, ceiling = float(cells[5]), float(cells[-2]), float(cells[-1])
    # the ratio and the ceiling come from two timed passes, so on a loaded machine
    # either may come out above the other (the test above holds them in one pass)
    assert ratio > 0 and outside > 0
    assert 0 < ceiling <= 1  # a share of the step, not microseconds


@pytest.mark.parametrize(
    ("mode", "said"), [("off", "bindings (PEPCRL_FASTPATH=off)"), ("auto", "")]
)
def test_bench_env_says_which_reads_the_world_steps_with(
    mode: str, said: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PEPCRL_FASTPATH", mode)
    result = CliRunner().invoke(
        app,
        ["bench", "env", "tiny", "--rounds", "1", "--steps", "5", "--detail", "agents"],
        env={"COLUMNS": "200"},
    )
    assert result.exit_code == 0, result.output
    line = next(x for x in result.output.splitlines() if "the world's libsumo reads:" in x)
    assert (said or fastpath.status()) in line
