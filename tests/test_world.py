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
