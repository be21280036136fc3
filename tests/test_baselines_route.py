"""The baselines' route features (``BaselineConfig.route_features``): pursuer n's three
per-turn road distances toward its target end s^n and g when acting and when training,
T3OMVP's self tokens carry them, and runs from before the field keep their state."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import maps
from pepcrl_tools.agents import registry
from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec
from pepcrl_tools.agents.train import run_episode
from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.world import PursuitWorld

ALGOS = tuple(registry.BASELINES)
N, M = 3, 2


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def tiny() -> RoadNetwork:
    return RoadNetwork.from_file(maps.resolve("tiny")[0])


def _spec(algo: str, algo_cfg=None):
    base = LearnerSpec(
        n_pursuers=N, n_evaders=M,
        cognition=CognitionConfig(conv_channels=(4,), feature_hidden=16, feature_dim=8),
        dqn=DQNConfig(**{**registry.dqn_defaults(algo), "hidden": (16,), "batch_size": 8}),
        pn=PNConfig(), train=TrainConfig(algo=algo, epochs=2, max_cap=6, seed=4),
    )  # fmt: skip
    return registry.make_spec(base, algo_cfg)


def _by_hand(route: np.ndarray, lane_p, lane_e, targets) -> np.ndarray:
    """(N, 3): route[lane of pursuer n, lane of its target], zeros without a target."""
    out = np.zeros((len(lane_p), 3), np.float32)
    for n, (lp, tg) in enumerate(zip(lane_p, targets, strict=True)):
        if tg >= 0:
            out[n] = route[int(lp), int(lane_e[int(tg)])]
    return out


@pytest.fixture(scope="module")
def episode(tiny):
    """A short exploring episode on the tiny map, its reset frame and one later frame."""
    learner = registry.make_learner(_spec("dqn"), MapEncoding.from_network(tiny))
    world = PursuitWorld(tiny, Scenario(n_pursuers=N, n_evaders=M), SimConfig(max_steps=40))
    try:
        res = run_episode(world, learner.policy, seed=11, epsilon=1.0,
                          rngs=learner.explore_rngs(0, 0))  # fmt: skip
        frames = [world.reset(seed=11)]
        for t in range(20):  # spread out from the start junctions
            frames.append(world.step(np.array([t % 3, 1, 2]), np.zeros(N, np.int64)))
    finally:
        world.close()
    return res.arrays, frames[0], frames[-1]


@pytest.mark.parametrize("algo", ALGOS)
def test_acting_and_training_states_end_with_the_route_toward_the_target(tiny, episode, algo):
    arrays, first, later = episode
    enc = MapEncoding.from_network(tiny)
    learner = registry.make_learner(_spec(algo), enc)
    plain = registry.make_learner(
        _spec(algo, registry.config_class(algo)(route_features=False)), enc
    )
    assert learner.route and not plain.route
    assert (learner.s_dim, learner.g_dim) == (plain.s_dim + 3, plain.g_dim + 3 * N)
    seen = 0.0
    for frame in (first, later):
        learner.policy.reset(0)
        obs = learner.policy.observe(frame)
        want = _by_hand(enc.route, frame.pursuer_lane, frame.evader_lane, obs.targets)
        np.testing.assert_array_equal(obs.states[:, -3:], want)
        np.testing.assert_array_equal(obs.global_state(N, 800.0)[-3 * N :], want.ravel())
        # the columns before are the plain state's
        np.testing.assert_array_equal(obs.states[:, :-3], plain.policy.observe(frame).states)
        seen += float(np.abs(want).sum())
        # the batched decision still equals the per-agent loop with the extra inputs
        a, b = learner.policy.act(frame), learner.policy.act_per_agent(frame)
        np.testing.assert_array_equal(a.actions, b.actions)
    assert seen > 0.0  # some pursuer is away from its target's meeting edge
    # training: the same columns from G's rows (lanes read back from the loc codes)
    learner.buffer.add_episode(arrays)
    pos, t = learner.buffer.draw(np.random.default_rng(0), N, 8)
    jb = learner.buffer.sample_rows(pos, t)
    views = learner.states(jb, next_state=False, grad=False)
    for r in range(jb.t0.shape[0]):
        _, le, lane_p, _, _ = learner.buffer.frames(jb.episode[r : r + 1], jb.t0[r : r + 1])
        lane_e = enc.lanes_of(le[0])
        want = _by_hand(enc.route, lane_p[0], lane_e, jb.rows.targets[r])
        np.testing.assert_array_equal(views["s"][r, :, -3:].numpy(), want)
        np.testing.assert_array_equal(views["g"][r, -3 * N :].numpy(), want.ravel())
    nxt = learner.states(jb, next_state=True, grad=False)
    r = 0
    _, le, lane_p, _, _ = learner.buffer.frames(jb.episode[:1], jb.t1[:1])
    want = _by_hand(enc.route, lane_p[0], enc.lanes_of(le[0]), jb.rows.next_targets[r])
    np.testing.assert_array_equal(nxt["s"][r, :, -3:].numpy(), want)


def test_t3omvp_self_token_carries_its_route_and_the_others_zeros(tiny, episode):
    _, first, later = episode
    enc = MapEncoding.from_network(tiny)
    learner = registry.make_learner(_spec("t3omvp"), enc)
    learner.policy.reset(0)
    obs = learner.policy.observe(later)
    tok = learner.policy.tokens(obs)[0]  # (N, N + M, X)
    want = _by_hand(enc.route, later.pursuer_lane, later.evader_lane, obs.targets)
    assert np.abs(want).sum() > 0.0
    np.testing.assert_array_equal(tok[:, 0, -3:], want)
    np.testing.assert_array_equal(tok[:, 1:, -3:], 0.0)
    assert tok.shape[-1] == learner.agent.embed.in_features


@pytest.mark.parametrize("algo", ["dqn", "t3omvp"])
def test_runs_from_before_the_field_keep_their_states(tiny, algo):
    """An algo_config without route_features (an old manifest) reads back as off."""
    stored = _spec(algo).to_dict()
    stored["algo_config"].pop("route_features")
    spec = registry.spec_from_dict(stored)
    assert spec.algo_cfg.route_features is False
    assert spec.algo_cfg.to_dict() == stored["algo_config"]  # its own bytes back
    old = registry.make_learner(spec, MapEncoding.from_network(tiny))
    new = registry.make_learner(_spec(algo), MapEncoding.from_network(tiny))
    assert not old.route and old.s_dim == new.s_dim - 3
    assert dataclasses.replace(spec.algo_cfg, route_features=True) == new.cfg
