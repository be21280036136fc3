"""The compiled libsumo reads (:mod:`pepcrl_tools.sim.fastpath`): the same values as the
bindings, a fallback where they cannot be built, and the switch that chooses.

The frames of whole episodes, with the compiled reads and without, are held to the
committed fixture in ``tests/test_frames_fixture.py``; here each read is compared with
the bindings' value by value on a live world.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libsumo")

import libsumo  # noqa: E402
import libsumo._libsumo as raw  # noqa: E402

import maps  # noqa: E402
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig, background, fastpath, observe  # noqa: E402
from pepcrl_tools.sim.world import PursuitWorld  # noqa: E402


def _compiled() -> None:
    if fastpath._load()[0] is None:
        pytest.skip(f"the compiled reads cannot be built here: {fastpath._load()[1]}")


@pytest.fixture
def world(monkeypatch: pytest.MonkeyPatch) -> Iterator[PursuitWorld]:
    monkeypatch.setenv("PEPCRL_FASTPATH", "auto")
    _compiled()
    path, n_bg, _ = maps.resolve("grid3x3")
    w = PursuitWorld(
        RoadNetwork.from_file(path),
        Scenario.parse("P6-E3"),
        SimConfig(detail="full", background_jam_time=10.0),
        n_background=n_bg,
    )
    try:
        yield w
    finally:
        w.close()


def _drive(w: PursuitWorld, steps: int) -> Iterator[int]:
    w.reset(seed=4)
    rng = np.random.default_rng(0)
    for k in range(steps):
        w.step(rng.integers(0, 3, w.scenario.n_pursuers), np.zeros(w.scenario.n_pursuers))
        yield k


def test_every_compiled_read_equals_the_bindings_value_by_value(world: PursuitWorld) -> None:
    w = world
    internal_seen = jams_seen = waiting_seen = False
    for k in _drive(w, 60):
        fast = w._fast
        assert fast is not None
        bound = np.fromiter(map(raw.lane_getLastStepVehicleNumber, w._count_ids), np.int64)
        want = np.bincount(w._count_target, weights=bound, minlength=w.network.n_lanes)
        got = fast.lane_counts()
        assert got is not None and np.array_equal(got, want.astype(np.int64)), f"step {k}"
        xy = itertools.chain.from_iterable(map(raw.vehicle_getPosition, w._bg_sorted))
        want_xy = np.fromiter(xy, np.float32).reshape(-1, 2)
        waiting_seen |= bool((want_xy[:, 0] <= -1e9).any())
        want_xy = want_xy[want_xy[:, 0] > -1e9]  # (not yet inserted: left out)
        got_xy = fast.positions()
        assert got_xy is not None and np.array_equal(got_xy, want_xy), f"step {k}"
        present = [v for v in w._bg_ids if v in set(libsumo.vehicle.getIDList())]
        rows = np.array([w._bg_index[v] for v in present], np.int64)
        route = np.array([raw.vehicle_getRouteIndex(v) for v in present])
        due = np.flatnonzero((route >= 0) & (w._bg_route_len[rows] - 2 <= route)).tolist()
        assert fast.route_due(rows) == due, f"step {k}"
        # the jam fuse's poll, compiled and through the bindings, from the same state
        before = w._bg_ask_from.copy()
        tick, slack, dt = w._bg_tick + 7, 10.0 - 1.0, w.config.step_length
        got_jam = fast.jam_poll(rows, tick, slack, dt, 10.0)
        got_ask = w._bg_ask_from.copy()
        w._bg_ask_from[:] = before
        ids = [w._bg_ids[i] for i in rows.tolist()]
        assert got_jam == background._jam_poll(w, ids, rows, tick, slack), f"step {k}"
        assert np.array_equal(got_ask, w._bg_ask_from), f"step {k}"
        jams_seen |= bool(got_jam)
        got_agents = fast.agents()
        w._fast = None  # the bindings' path of the same read
        try:
            want_agents = observe.read_agents(w)
        finally:
            w._fast = fast
        assert got_agents is not None and want_agents[3] is None
        assert got_agents[0] == want_agents[0] and got_agents[1] == want_agents[1]
        assert np.array_equal(got_agents[2], want_agents[2]), f"step {k}"
        on_lane = [li for li in want_agents[0] if li >= 0]
        bv = np.clip(want - np.bincount(on_lane, minlength=len(want)), 0, 32767)
        assert got_agents[3] is not None and np.array_equal(got_agents[3], bv.astype(np.int16))
        internal_seen |= 1 in got_agents[1]
    # the drive saw agents on junction-internal lanes, where the lane position reads 0,
    # vehicles at the jam fuse, and background vehicles waiting to be inserted again
    assert internal_seen and jams_seen and waiting_seen


def test_unknown_ids_read_as_the_bindings_fallbacks_have_them(world: PursuitWorld) -> None:
    w = world
    w.reset(seed=1)
    lib = fastpath.library()
    assert lib is not None
    reads = fastpath.Reads(lib, ["no-such-lane"], np.zeros(1, np.intp), 1, {})
    # a lane count that throws: None, for the caller to redo it through the bindings
    # (which raise TraCIException there, as before)
    assert reads.lane_counts() is None
    with pytest.raises(libsumo.TraCIException):
        raw.lane_getLastStepVehicleNumber("no-such-lane")
    ask_from = np.zeros(2)
    reads.set_background(["ghost", w._bg_ids[0]], ["ghost"], np.zeros(2, np.int64), ask_from)
    assert 0 not in reads.route_due(None)  # its route index reads -1: never due
    # its waiting time reads 0.0, as background.waiting_time has it: not jammed, asked
    # again when a fuse of 5 s less a step could have come
    assert 0 not in reads.jam_poll(np.array([0]), 0, 4.0, 1.0, 5.0)
    assert ask_from[0] == 4.0
    assert reads.positions() is None
    # a destination for a vehicle that is not there: False, its route length kept
    assert not reads.change_target("ghost", w.network.edges[0].id, 0)
    assert reads._route_len[0] == 0
    vid = next(v for v in w._bg_ids if v in set(libsumo.vehicle.getIDList()))
    reads._vehicles = fastpath.Names(lib, [vid])  # row 1 of route_len is this vehicle's
    edge = w.network.edges[int(w._main_edges[-1])].id
    assert reads.change_target(vid, edge, 1)
    route = libsumo.vehicle.getRoute(vid)
    assert route[-1] == edge and reads._route_len[1] == len(route)
    reads.set_agents(["ghost", w._agent_ids[0]])
    got = reads.agents()
    assert got is not None and got[0][0] == -2  # on no lane: the frame keeps its last state
    assert got[0][1] == -1  # a lane the (empty) map lacks


def test_auto_falls_back_to_the_bindings_where_the_library_cannot_be_built(
    monkeypatch: pytest.MonkeyPatch, no_compiler: Path
) -> None:
    monkeypatch.setenv("PEPCRL_FASTPATH", "auto")
    assert fastpath.library() is None
    assert fastpath.status().startswith("bindings (false failed")
    monkeypatch.setenv("PEPCRL_FASTPATH", "on")
    with pytest.raises(fastpath.FastPathError, match="PEPCRL_FASTPATH=on"):
        fastpath.library()
    assert not list(no_compiler.glob("*.so"))  # nothing half-built left


def test_the_library_is_built_once_into_its_cache(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("PEPCRL_FASTPATH", "on")
    _compiled()
    cache = tmp_path / "cache"
    monkeypatch.setenv("PEPCRL_FASTPATH_CACHE", str(cache))
    fastpath._load.cache_clear()
    try:
        assert fastpath.library() is not None
        built = list(cache.iterdir())
        assert len(built) == 1 and built[0].suffix == ".so"
        stamp = built[0].stat().st_mtime_ns
        fastpath._load.cache_clear()
        assert fastpath.library() is not None
        assert list(cache.iterdir()) == built and built[0].stat().st_mtime_ns == stamp
        assert fastpath.status() == "compiled reads"
    finally:
        fastpath._load.cache_clear()


@pytest.mark.parametrize("value", ["sometimes", "2"])
def test_a_bad_switch_is_a_configuration_error(monkeypatch: pytest.MonkeyPatch, value: str) -> None:
    monkeypatch.setenv("PEPCRL_FASTPATH", value)
    with pytest.raises(fastpath.FastPathError, match="auto, on or off"):
        fastpath.library()


def test_off_means_the_bindings(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PEPCRL_FASTPATH", "off")
    assert fastpath.library() is None
    assert fastpath.status() == "bindings (PEPCRL_FASTPATH=off)"


def _bare_reads(monkeypatch: pytest.MonkeyPatch) -> fastpath.Reads:
    """Compiled reads with no lanes and no world: for the tests of pure arithmetic."""
    monkeypatch.setenv("PEPCRL_FASTPATH", "auto")
    _compiled()
    lib = fastpath.library()
    assert lib is not None
    return fastpath.Reads(lib, [], np.zeros(0, np.intp), 0, {})


def _as_last_two_reads(reads: fastpath.Reads, now: np.ndarray, prev: np.ndarray) -> None:
    """Agent fields as if the last read gave ``now`` and the one before ``prev``."""
    reads.set_agents([f"a{i}" for i in range(len(now) // 5)])
    reads._turn = 1  # as after a read into the second buffer
    reads._fields[1][:], reads._fields[0][:] = now, prev


def test_the_compiled_capture_test_answers_as_capture_possible(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from pepcrl_tools.sim.capture import capture_possible

    reads = _bare_reads(monkeypatch)
    rng = np.random.default_rng(3)
    answers = set()
    for trial in range(3000):
        n, m = int(rng.integers(1, 9)), int(rng.integers(1, 5))
        v = n + m
        spread = float(rng.choice([30.0, 100.0, 400.0]))
        prev = np.zeros(5 * v, np.float32)
        prev[v : 3 * v] = rng.uniform(0, spread, 2 * v)
        now = prev.copy()
        now[v : 3 * v] += rng.normal(0, 8, 2 * v).astype(np.float32)
        if trial % 3 == 0:  # a pursuer exactly at reach of an evader, give or take an ulp
            now[v : v + 2] = now[v + 2 * n : v + 2 * n + 2] + np.float32(15.0)
            prev[v : v + 2] = now[v : v + 2]
            prev[v + 2 * n : v + 2 * n + 2] = now[v + 2 * n : v + 2 * n + 2]
        d_min, length = float(rng.uniform(1, 10)), float(rng.uniform(0, 5))
        xy_now, xy_prev = now[v : 3 * v].reshape(-1, 2), prev[v : 3 * v].reshape(-1, 2)
        want = capture_possible(
            d_min,
            length,
            xy_now[:n].tolist(),
            xy_prev[:n].tolist(),
            xy_now[n:].tolist(),
            xy_prev[n:].tolist(),
        )
        _as_last_two_reads(reads, now, prev)
        got = reads.may_capture(n, m, d_min + 2.0 * length)
        assert got == want, f"trial {trial}"
        answers.add(got)
    assert answers == {True, False}


@pytest.mark.parametrize("rule", ["swept", "point"])
def test_the_compiled_near_capture_test_agrees_with_the_rule_to_a_micrometre(
    monkeypatch: pytest.MonkeyPatch, rule: str
) -> None:
    """Random encounters: with d_min just above the closest distance numpy's rule finds,
    the compiled test must say near (capture_matrix then decides, and captures); with
    d_min 10 micrometres below it, it must say not near. So it agrees with the rule's
    own distances to within 10 micrometres, and never rules out a capture."""
    from pepcrl_tools.sim.capture import SWEPT_SUBSTEPS, body_distance_swept, point_distance

    reads = _bare_reads(monkeypatch)
    rng = np.random.default_rng(5)
    length = 5.0
    for trial in range(600):
        n, m = int(rng.integers(1, 5)), int(rng.integers(1, 4))
        v = n + m
        prev = np.zeros(5 * v, np.float32)
        prev[v : 3 * v] = rng.uniform(0, 40, 2 * v)
        prev[4 * v :] = rng.uniform(0, 360, v)
        now = prev.copy()
        now[v : 3 * v] += rng.uniform(-15, 15, 2 * v).astype(np.float32)
        now[4 * v :] = (prev[4 * v :] + rng.uniform(-90, 90, v)).astype(np.float32) % 360
        xy0, xy1 = prev[v : 3 * v].reshape(-1, 2), now[v : 3 * v].reshape(-1, 2)
        a0, a1 = prev[4 * v :], now[4 * v :]
        if rule == "swept":
            d = body_distance_swept(
                xy0[:n], a0[:n], xy1[:n], a1[:n], xy0[n:], a0[n:], xy1[n:], a1[n:],
                length=length,
            )  # fmt: skip
        else:
            d = point_distance(xy1[:n], xy1[n:])
        closest = float(d.min())
        _as_last_two_reads(reads, now, prev)
        near = reads.near_capture(n, rule, closest + 1e-9, length, SWEPT_SUBSTEPS)
        assert near, f"trial {trial}: a capture at d_min {closest + 1e-9} ruled out"
        if closest > 1e-4:
            far = reads.near_capture(n, rule, closest - 1e-5, length, SWEPT_SUBSTEPS)
            assert not far, f"trial {trial}: near at 10 um below the rule's distance"


_STEP_THEN_RERUN = """
import sys
from pepcrl_tools.cli.main import main

def run(*args):
    sys.argv = ["pepcrl-tools", *args]
    try:
        main()
    except SystemExit as exc:
        return exc.code
    return 0

out = sys.argv[1]
assert run("record", "--map", "tiny", "--scenario", "P3-E1", "--algo", "greedy",
           "--episodes", "1", "--max-steps", "20", "--out", out) == 0
assert run("view", out, "--spawn") == 2  # (no display: one line, exit 2)
"""


def test_a_process_that_steps_with_the_compiled_reads_then_uses_rerun_exits_cleanly(
    tmp_path: Path,
) -> None:
    """libsumo's symbols stay local to it: made global, they took the place of Rerun's
    own, and the process died at exit (double free, exit 134)."""
    import os
    import subprocess
    import sys

    _compiled()
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["PEPCRL_FASTPATH"] = "on"
    done = subprocess.run(
        [sys.executable, "-c", _STEP_THEN_RERUN, str(tmp_path / "run")],
        env=env, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-800:]
