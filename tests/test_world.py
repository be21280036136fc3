"""The libsumo world: determinism, vehicles, the PettingZoo face, a full greedy episode."""

from __future__ import annotations

import dataclasses

import libsumo
import numpy as np
import pytest

import maps
from pepcrl_tools.agents.heuristics import GreedyInterceptor, make_heuristic
from pepcrl_tools.runner import run_episode
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.env import PursuitParallelEnv
from pepcrl_tools.sim.world import AGENT_TYPE, PursuitWorld


@pytest.fixture(scope="module")
def tiny():
    path, n_bg, _ = maps.resolve("tiny")
    return RoadNetwork.from_file(path), n_bg


def _trajectory(world, policy, seed, steps=80):
    frames = [world.reset(seed=seed)]
    policy.reset(seed)
    while len(frames) <= steps and not (frames[-1].terminated or frames[-1].truncated):
        d = policy.act(frames[-1])
        frames.append(world.step(d.actions, d.targets))
    return frames


def _same(fa, fb) -> bool:
    for f in dataclasses.fields(fa):
        a, b = getattr(fa, f.name), getattr(fb, f.name)
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            if not np.array_equal(a, b, equal_nan=True):
                return False
        elif a != b:
            return False
    return True


def test_same_seed_same_trajectory_other_seed_differs(tiny):
    net, n_bg = tiny
    sc = Scenario.parse("P3-E1")
    world = PursuitWorld(net, sc, SimConfig(max_steps=120), n_background=n_bg)
    pol = make_heuristic("random", net, sc)
    try:
        a = _trajectory(world, pol, seed=7)
        b = _trajectory(world, pol, seed=7)
        c = _trajectory(world, pol, seed=8)
    finally:
        world.close()
    assert len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    assert not all(_same(x, y) for x, y in zip(a, c, strict=False))


def test_detail_changes_what_is_read_never_what_is_simulated(tiny):
    """The same seed at detail ``agents`` and ``full`` gives the same episode, frame for
    frame; only ``full`` carries the background vehicles' positions (``record``'s default
    is ``agents``, so this is what a log at either detail can be compared on)."""
    net, n_bg = tiny
    sc = Scenario.parse("P3-E1")
    got = {}
    for detail in ("agents", "full"):
        world = PursuitWorld(net, sc, SimConfig(max_steps=120, detail=detail), n_background=n_bg)
        try:
            got[detail] = _trajectory(world, make_heuristic("random", net, sc), seed=5, steps=120)
        finally:
            world.close()
    a, f = got["agents"], got["full"]
    assert len(a) == len(f) > 40
    assert all(x.background_xy is None for x in a)
    assert all(x.background_xy is not None and len(x.background_xy) > 0 for x in f[1:])
    assert all(
        _same(x, dataclasses.replace(y, background_xy=None)) for x, y in zip(a, f, strict=True)
    )


def test_reset_places_agents_at_diagonal_corners_at_rest(tiny):
    net, n_bg = tiny
    sc = Scenario.parse("P3-E2")
    world = PursuitWorld(net, sc, SimConfig(), n_background=n_bg)
    try:
        f = world.reset(seed=1)
        p_corner, e_corner = net.start_corners()
        jxy = dict(zip(net.junctions, net.junction_xy, strict=True))
        assert (f.pursuer_speed == 0).all() and (f.evader_speed == 0).all()
        assert np.linalg.norm(f.pursuer_xy - jxy[p_corner], axis=1).max() < 40
        assert np.linalg.norm(f.evader_xy - jxy[e_corner], axis=1).max() < 40
        # Table I vehicles, with no random speed deviation
        assert libsumo.vehicle.getTypeID("p0") == AGENT_TYPE == libsumo.vehicle.getTypeID("e0")
        assert libsumo.vehicletype.getMaxSpeed(AGENT_TYPE) == 20.0
        assert libsumo.vehicletype.getAccel(AGENT_TYPE) == 0.5
        assert libsumo.vehicletype.getDecel(AGENT_TYPE) == 4.5
        assert libsumo.vehicle.getSpeedFactor("p0") == 1.0
        assert libsumo.vehicle.getTypeID("bg0") == "DEFAULT_VEHTYPE"
        # background traffic stays constant in count while the episode runs
        counts = []
        for _ in range(60):
            f = world.step(np.ones(3, int), np.zeros(3, int))
            counts.append(sum(1 for v in libsumo.vehicle.getIDList() if v.startswith("bg")))
        assert min(counts) == max(counts) == n_bg
        assert f.bv.sum() <= n_bg and f.bv.dtype == np.int16
        assert f.background_xy is not None and f.background_xy.shape[1] == 2
    finally:
        world.close()


def test_too_many_background_vehicles_is_rejected(tiny):
    net, _ = tiny
    with pytest.raises(ValueError, match="background vehicles exceed"):
        PursuitWorld(net, Scenario.parse("P3-E1"), SimConfig(), n_background=10**6)


def test_parallel_api(tiny):
    from pettingzoo.test import parallel_api_test

    net, n_bg = tiny
    env = PursuitParallelEnv(
        net, Scenario.parse("P3-E1"), SimConfig(max_steps=50), n_background=n_bg
    )
    try:
        parallel_api_test(env, num_cycles=60)
        obs, infos = env.reset(seed=3)
        agent = env.possible_agents[0]
        assert env.observation_space(agent).contains(obs[agent])
        assert infos[agent]["rt"].shape == (net.n_lanes, net.n_lanes)
    finally:
        env.close()


def test_greedy_episode_grid3x3_through_parallel_env():
    path, n_bg, _ = maps.resolve("grid3x3")
    net = RoadNetwork.from_file(path)
    sc = Scenario.parse("P6-E3")
    greedy = GreedyInterceptor(net, sc)
    env = PursuitParallelEnv(net, sc, n_background=n_bg, target_fn=lambda f: greedy.act(f).targets)
    try:
        env.reset(seed=11)
        steps = 0
        while env.agents:
            acts = greedy.act(env.frame).actions
            _, rewards, terms, truncs, _ = env.step(
                {a: int(acts[i]) for i, a in enumerate(env.possible_agents)}
            )
            steps += 1
        assert steps == env.frame.step
        assert all(terms.values()) or all(truncs.values())
        assert steps <= 800
    finally:
        env.close()


def test_run_episode_summary_matches_frames(tiny):
    net, n_bg = tiny
    sc = Scenario.parse("P3-E1")
    world = PursuitWorld(net, sc, SimConfig(max_steps=300), n_background=n_bg)
    frames = []
    try:
        s = run_episode(
            world, make_heuristic("greedy", net, sc), 5, on_step=lambda f, d: frames.append(f)
        )
    finally:
        world.close()
    assert s.steps == frames[-1].step == len(frames) - 1
    assert s.success == frames[-1].terminated
    total = np.sum([f.pursuer_reward for f in frames], axis=0)
    np.testing.assert_allclose(s.reward_per_agent, total, rtol=1e-5)
    assert [c.evader for c in s.captures] == [c.evader for f in frames for c in f.captures]


def test_reset_waits_past_30_s_for_a_gap_at_a_busy_corner():
    # this grid3x3 episode (a training episode of a seed-2 run) needs 34 s before every
    # pursuer finds a gap in the corner's traffic; a 30 s limit aborted the whole run
    from pepcrl_tools.agents.train import episode_seed

    path, n_bg, _ = maps.resolve("grid3x3")
    world = PursuitWorld(
        RoadNetwork.from_file(path), Scenario(n_pursuers=6, n_evaders=3), SimConfig(),
        n_background=n_bg,
    )  # fmt: skip
    frame = world.reset(episode_seed(2, "train", 51, 0))
    warmup = SimConfig().warmup_steps * SimConfig().step_length
    assert frame.sim_time - warmup > 30
    assert frame.pursuer_lane.shape == (6,) and (frame.pursuer_lane >= 0).all()
    world.close()


def test_world_rewards_are_eq14_by_the_one_reward_function(tiny, monkeypatch):
    """Every frame's reward is eq. 14 recomputed by hand from the frames themselves
    (V = 400 to the group whose target was captured, else -0.02 t + 5 (d_{t-1} - d_t)),
    and the world gets it from ``sim.reward.pursuit_rewards``: no copy of its own."""
    from pepcrl_tools.sim import reward

    calls = []
    real = reward.pursuit_rewards

    def spy(**kwargs):
        calls.append(kwargs["step"])
        return real(**kwargs)

    monkeypatch.setattr(reward, "pursuit_rewards", spy)
    net, n_bg = tiny
    sc = Scenario.parse("P3-E1")
    world = PursuitWorld(net, sc, SimConfig(max_steps=300), n_background=n_bg)
    frames = []
    try:
        run_episode(
            world, make_heuristic("greedy", net, sc), 5, on_step=lambda f, d: frames.append(f)
        )
    finally:
        world.close()
    assert calls == list(range(1, len(frames)))
    captured_any = False
    for prev, f in zip(frames, frames[1:], strict=False):
        caught = {c.evader for c in f.captures}
        for n in range(sc.n_pursuers):
            t = int(f.pursuer_target[n])
            if t >= 0 and t in caught:
                expected = 400.0
                captured_any = True
            else:
                dp = np.linalg.norm(prev.pursuer_xy[n].astype(float) - prev.evader_xy[t])
                dn = np.linalg.norm(f.pursuer_xy[n].astype(float) - f.evader_xy[t])
                expected = -0.02 * f.step + 5.0 * (dp - dn)
            assert f.pursuer_reward[n] == pytest.approx(expected, abs=1e-3), (f.step, n)
    assert captured_any


def test_summary_counts_stand_still_steps(tiny):
    net, n_bg = tiny
    sc = Scenario.parse("P3-E1")
    world = PursuitWorld(net, sc, SimConfig(max_steps=200), n_background=n_bg)
    frames = []
    try:
        s = run_episode(
            world, make_heuristic("greedy", net, sc), 3, on_step=lambda f, d: frames.append(f)
        )
    finally:
        world.close()
    later = frames[1:]
    p_still = np.sum([f.pursuer_speed < 0.1 for f in later], axis=0)
    e_still = np.sum(
        [(f.evader_speed < 0.1) & ~p.evader_captured for p, f in zip(frames, later, strict=False)],
        axis=0,
    )
    assert s.pursuer_still_steps.tolist() == p_still.tolist()
    assert s.evader_still_steps.tolist() == e_still.tolist()
    assert p_still.sum() > 0  # they start at rest and accelerate at 0.5 m/s^2
    assert s.collisions == 0 and s.agent_collisions == 0


def test_sumo_warnings_are_kept_per_episode_and_counted(tiny, tmp_path):
    """A teleport fuse of 3 s on a crowded tiny map makes SUMO warn; the world keeps its
    log per episode seed, and the summary counts the warning lines."""
    net, _ = tiny
    sc = Scenario.parse("P3-E1")
    cfg = SimConfig(time_to_teleport=3, background_jam_time=0, max_steps=40, detail="agents")
    world = PursuitWorld(net, sc, cfg, n_background=60, warnings_dir=tmp_path / "w")
    try:
        s = run_episode(world, make_heuristic("random", net, sc), 1)
    finally:
        world.close()
    log = tmp_path / "w" / "seed-1.log"
    lines = [ln for ln in log.read_text().splitlines() if ln.startswith("Warning:")]
    assert s.sumo_warnings == len(lines) > 0
    assert any("Teleporting vehicle" in ln for ln in lines)


def test_background_jam_time_takes_background_out_of_jams(tiny):
    """With a 5 s fuse on a crowded map the world moves background vehicles out of jams
    (and counts them); with 0 it never does."""
    net, _ = tiny
    sc = Scenario.parse("P3-E1")
    counts = []
    for jam in (5.0, 0.0):
        cfg = SimConfig(background_jam_time=jam, max_steps=60, detail="agents")
        world = PursuitWorld(net, sc, cfg, n_background=60)
        try:
            counts.append(
                run_episode(world, make_heuristic("random", net, sc), 1).background_unjams
            )
        finally:
            world.close()
    assert counts[0] > 0 and counts[1] == 0


@pytest.mark.parametrize("reads", ["off", "auto"])
def test_a_collision_with_a_pursuer_is_counted_and_the_step_goes_on(tiny, reads, monkeypatch):
    """A background vehicle put onto a pursuer (moveToXY) collides with it in the next
    step: SUMO warns and removes nobody, the world counts the collision as an agent's,
    and the frames go on as they do without compiled reads (PEPCRL_FASTPATH=off)."""
    net, n_bg = tiny
    sc = Scenario.parse("P3-E1")

    def play() -> tuple[list, PursuitWorld]:
        world = PursuitWorld(net, sc, SimConfig(max_steps=60, detail="full"), n_background=n_bg)
        go = np.ones(sc.n_pursuers, np.int64), np.zeros(sc.n_pursuers, np.int64)
        frames = [world.reset(seed=3)]
        frames += [world.step(*go) for _ in range(5)]
        bg = next(v for v in world._bg_ids if v in libsumo.vehicle.getIDList())
        x, y = libsumo.vehicle.getPosition("p0")
        libsumo.vehicle.moveToXY(bg, "", -1, x, y, libsumo.vehicle.getAngle("p0"), keepRoute=2)
        frames += [world.step(*go) for _ in range(10)]
        return frames, world

    monkeypatch.setenv("PEPCRL_FASTPATH", reads)
    frames, world = play()
    try:
        s = world.summary()
    finally:
        world.close()
    assert s.collisions >= 1 and s.agent_collisions >= 1
    assert frames[-1].step == 15 and frames[-1].pursuer_xy.shape == (3, 2)
    monkeypatch.setenv("PEPCRL_FASTPATH", "off")
    plain, world = play()
    world.close()
    assert all(_same(a, b) for a, b in zip(frames, plain, strict=True))
