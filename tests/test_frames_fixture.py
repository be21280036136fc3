"""The world's frames and the writer's bytes stay what they were: the committed fixture.

Each episode of :data:`framefix.EPISODES` is replayed (same map, scenario, seed, greedy
policy) and every StepFrame field is compared with the fixture exactly (NaN equal to
NaN), and the sha256 of its MCAP log with the one stored. A change of the step's
libsumo reads, of the background traffic rules or of the encoder that moves a single
value or byte fails here, naming the episode, the field and the first frame that differs.
Each episode is played twice: with the compiled reads of :mod:`pepcrl_tools.sim.fastpath`
and through libsumo's bindings.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("libsumo")

import framefix  # noqa: E402


@pytest.fixture(scope="module")
def stored() -> dict[str, np.ndarray]:
    with np.load(framefix.FIXTURE) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("reads", ["compiled", "bindings"])
@pytest.mark.parametrize("k", range(len(framefix.EPISODES)))
def test_frames_and_log_match_the_fixture(
    stored: dict[str, np.ndarray], k: int, reads: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pepcrl_tools.sim import fastpath

    monkeypatch.setenv("PEPCRL_FASTPATH", "on" if reads == "compiled" else "off")
    if reads == "compiled" and fastpath._load()[0] is None:
        pytest.skip(f"the compiled reads cannot be built here: {fastpath._load()[1]}")
    spec = framefix.EPISODES[k]
    frames, digest = framefix.play(*spec)
    now = framefix.pack(frames, f"ep{k}")
    keys = sorted(x for x in stored if x.startswith(f"ep{k}/") and not x.endswith("log_sha256"))
    assert sorted(now) == keys, f"{spec}: the frame fields changed"
    for key in keys:
        a, b = now[key], stored[key]
        assert a.dtype == b.dtype, f"{spec} {key}: dtype {a.dtype}, fixture {b.dtype}"
        assert a.shape == b.shape, f"{spec} {key}: shape {a.shape}, fixture {b.shape}"
        if not np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
            diff = a != b
            if a.dtype.kind == "f":
                diff &= ~(np.isnan(a) & np.isnan(b))
            bad = np.flatnonzero(diff.reshape(len(a), -1).any(1))
            pytest.fail(f"{spec} {key}: first differing row {int(bad[0])}")
    assert digest == str(stored[f"ep{k}/log_sha256"]), f"{spec}: the MCAP log bytes changed"
    # the fixture is not trivial: agents move, background vehicles are there
    assert now[f"ep{k}/pursuer_speed"].max() > 5.0
    assert now[f"ep{k}/bv"].sum() > 0


def test_profile_of_a_step_names_sumo_and_the_world() -> None:
    from pepcrl_tools.bench.env import profile_map

    p = profile_map("tiny", steps=10, scenario="P3-E1", rounds=2, recorded=True)
    assert p.recorded and p.steps == 10 and p.total_us > 0
    names = [r.function for r in p.rows]
    assert any("simulation_step" in n for n in names)
    assert all(r.cum_us >= r.own_us >= 0 for r in p.rows)
    own = sorted((r.own_us for r in p.rows), reverse=True)
    assert own == [r.own_us for r in p.rows]  # ranked by time of their own
