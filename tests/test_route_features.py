"""The route features (``DQNConfig.route_features``, a departure from the paper's state):
one road distance per turn toward the target, the same when acting and when training."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import maps
from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.agents.encoding import ROUTE_UNREACHABLE, MapEncoding, route_table
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner, load_policy
from pepcrl_tools.agents.train import run_episode
from pepcrl_tools.sim.config import Scenario, SimConfig
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.sim.world import PursuitWorld


@pytest.fixture(scope="module")
def tiny() -> RoadNetwork:
    return RoadNetwork.from_file(maps.resolve("tiny")[0])


def test_route_table_is_the_turn_then_shortest_path_distance_to_the_meeting_edge(
    tiny: RoadNetwork,
):
    route = route_table(tiny)
    assert route is not None
    n_lanes = tiny.n_lanes
    assert route.shape == (n_lanes, n_lanes, 3)
    # recompute every entry from the turn table and Dijkstra, in metres
    raw = np.full((n_lanes, n_lanes, 3), np.inf)
    for i, lane in enumerate(tiny.lanes):
        for a in range(3):
            x = int(tiny.turn_edge[lane.edge, a])
            for j, other in enumerate(tiny.lanes):
                rev = int(tiny.reverse_edge[other.edge])
                g = rev if rev >= 0 and tiny.main_component[rev] else other.edge
                raw[i, j, a] = 0.0 if x == g else tiny.edges[x].length + tiny.dist_from(x)[g]
    finite = np.isfinite(raw)
    scale = raw[finite].max()
    np.testing.assert_allclose(route[finite], raw[finite] / scale, rtol=1e-6)
    assert (route[~finite] == ROUTE_UNREACHABLE).all()
    assert route[finite].min() == 0.0 and route[finite].max() == pytest.approx(1.0)
    # a turn that leads straight onto the meeting edge (head-on at lane j) costs nothing
    i = 0
    x = int(tiny.turn_edge[tiny.lanes[i].edge, 1])
    rev = int(tiny.reverse_edge[x])
    assert rev >= 0
    j = tiny.edges[rev].lanes[0]
    assert route[i, j, 1] == 0.0
    assert route[i, tiny.edges[x].lanes[0], 1] > 0.0  # behind the evader is not


def test_lane_codes_read_back_to_lane_indices(tiny: RoadNetwork):
    enc = MapEncoding.from_network(tiny)
    lanes = np.arange(tiny.n_lanes)
    loc = enc.loc(lanes, np.linspace(0.0, 50.0, tiny.n_lanes))
    np.testing.assert_array_equal(enc.lanes_of(loc), lanes)
    feats = enc.route_features(np.array([0, 1]), np.array([3, -1]))
    np.testing.assert_array_equal(feats[0], enc.route[0, 3])
    np.testing.assert_array_equal(feats[1], np.zeros(3, np.float32))


def _learner(
    net: RoadNetwork, algo: str, route: bool, teacher: str = "route", head: bool = False
) -> PEPCRLLearner:
    # decision 'step': transition t starts at frame t, so row 0 is the reset frame
    spec = LearnerSpec(
        n_pursuers=3,
        n_evaders=2,
        cognition=CognitionConfig(
            conv_channels=(4,), feature_hidden=16, feature_dim=8, n_heads=2, key_dim=4,
            target_teacher=teacher,
        ),  # type: ignore[arg-type]
        dqn=DQNConfig(hidden=(16,), batch_size=8, route_features=route, decision="step",
                      route_head=head),
        pn=PNConfig(hidden=16, embed_dim=8, theta_proj_dim=16, personal_set_size=3, k=2),
        train=TrainConfig(algo=algo, epochs=2, max_cap=6, updates_per_epoch=2, seed=4),
    )  # type: ignore[arg-type]
    return PEPCRLLearner(spec, MapEncoding.from_network(net))


def _episode_and_reset(net: RoadNetwork, learner: PEPCRLLearner):  # type: ignore[no-untyped-def]
    """One 30-step episode of the learner's policy on seed 11, and that seed's reset frame."""
    world = PursuitWorld(net, Scenario(n_pursuers=3, n_evaders=2), SimConfig(max_steps=30))
    try:
        return run_episode(world, learner.policy, seed=11), world.reset(seed=11)
    finally:
        world.close()


@pytest.mark.parametrize("algo", ["pepcrl", "b-mvp"])
def test_acting_and_training_states_carry_the_same_route_features(tiny, algo, tmp_path):
    torch.set_num_threads(1)
    learner = _learner(tiny, algo, route=True)
    plain = _learner(tiny, algo, route=False)
    assert learner.q_net.params_per_agent > plain.q_net.params_per_agent  # 3 more inputs
    res, frame = _episode_and_reset(tiny, learner)
    s_NS, tgt_N, _, _ = learner.policy.states(frame)
    lane_e = np.asarray(frame.evader_lane)
    tgt = tgt_N.numpy()
    want = learner.map.route_features(
        np.asarray(frame.pursuer_lane), np.where(tgt >= 0, lane_e[np.maximum(tgt, 0)], -1)
    )
    np.testing.assert_array_equal(s_NS[:, -3:].numpy(), want)
    assert np.abs(want).sum() > 0.0  # the pursuers start away from their targets
    learner.buffer.add_episode(res.arrays)
    batch = learner.buffer.gather(np.arange(3), np.zeros(3, np.int64))
    torch.testing.assert_close(learner._batch_states(batch, next_state=False, grad=False), s_NS)
    # the checkpoint carries the route table: a reloaded policy decides the same
    learner.save_checkpoint(tmp_path, 0)
    again = load_policy(tmp_path / "epoch_00000")
    assert again.route and again.map.route is not None
    np.testing.assert_array_equal(again.map.route, learner.map.route)
    torch.testing.assert_close(again.states(frame)[0], s_NS)


@pytest.mark.parametrize("teacher", ["value", "route"])
def test_target_loss_values_each_evader_with_its_own_route(tiny, teacher):
    """W_g's target loss asks what pursuing evader m is worth: the target network on the
    candidate state for m ('value'), which must carry the route toward m (not the
    behaviour target's), or minus the shortest route toward m ('route')."""
    torch.set_num_threads(1)
    learner = _learner(tiny, "pepcrl", route=True, teacher=teacher)
    world = PursuitWorld(tiny, Scenario(n_pursuers=3, n_evaders=2), SimConfig(max_steps=30))
    try:
        res = run_episode(world, learner.policy, seed=12)
    finally:
        world.close()
    learner.buffer.add_episode(res.arrays)
    # a target network that values a turn by its route alone, Q'_a = +route_a: only the
    # route features tell the evaders apart, and it prefers the one *farthest* by road,
    # so the 'value' teacher and the 'route' one (nearest by road) disagree on some rows
    with torch.no_grad():
        for w_, b_ in zip(learner.q_target.weights, learner.q_target.biases, strict=True):
            w_.zero_()
            b_.zero_()
        for a in range(3):
            learner.q_target.weights[0][:, -3 + a, a] = 1.0
            learner.q_target.weights[1][:, a, a] = 1.0
    n, bsz = 3, 8
    pos = np.repeat(np.arange(n), bsz)
    t = np.random.default_rng(2).integers(learner.buffer.entry_lengths()[pos])
    batch = learner.buffer.gather(pos, t)
    s, w, le, cap = learner._batch_cognition(batch, next_state=False, grad=False)
    cap = cap.clone()
    cap[1] = True  # a row of agent 0 with every evader caught: it counts 0
    loss_N = learner.target_loss(s, w, le, cap)
    assert torch.isfinite(loss_N).all()
    d, m = le.shape[2], le.shape[1]
    enc = learner.map
    want = np.zeros(n)
    checked = disagree = 0
    teachers: set[int] = set()
    with torch.no_grad():
        for r in range(n * bsz):
            agent = r // bsz
            own_lane = enc.lanes_of(s[r, :d].numpy())
            v, nearest = [], []
            for j in range(m):
                x = s[r].clone()
                x[d : 2 * d] = le[r, j]
                lane_j = enc.lanes_of(le[r, j].numpy())
                x[-3:] = torch.from_numpy(enc.route[own_lane, lane_j])
                checked += int(not torch.equal(x[-3:], s[r, -3:]))
                by_value = float(learner.q_target(x.expand(n, 1, -1))[agent, 0].max())
                by_route = -float(x[-3:].min())
                v.append(-np.inf if cap[r, j] else (by_value if teacher == "value" else by_route))
                nearest.append(-np.inf if cap[r, j] else by_route)
            if cap[r].all():
                continue
            disagree += int(np.argmax(v) != np.argmax(nearest))
            logits = np.where(cap[r].numpy(), -np.inf, w[r].numpy().astype(np.float64))
            logp = logits - np.log(np.exp(logits - logits.max()).sum()) - logits.max()
            want[agent] -= logp[int(np.argmax(v))] / bsz
            teachers.add(int(np.argmax(v)))
    assert checked > 0  # some candidate's route differs from the stored target's
    assert len(teachers) > 1  # the teacher does not always name the same evader
    assert (disagree > 0) == (teacher == "value")  # the two teachers are told apart
    np.testing.assert_allclose(loss_N.numpy(), want, rtol=1e-4, atol=1e-5)


def test_route_term_lowers_w_g_by_lambda_times_the_road_distance(tiny):
    """cognition.route_bias: W_g = ψ(...) - λ·D, on the batched and the per-step paths,
    and λ is a parameter the cognition optimizer trains."""
    torch.set_num_threads(1)
    learner = _learner(tiny, "pepcrl", route=True)
    cog = learner.cognition
    assert cog.route_gain is not None
    assert cog.route_gain.item() == CognitionConfig().route_bias == 30.0
    assert any(p is cog.route_gain for g in learner.cog_opt.param_groups for p in g["params"])
    world = PursuitWorld(tiny, Scenario(n_pursuers=3, n_evaders=2), SimConfig(max_steps=30))
    try:
        frame = world.reset(seed=13)
        for t in range(25):  # spread out from the start junctions
            frame = world.step(np.array([t % 3, 1, 2]), np.array([0, 1, 0]))
    finally:
        world.close()
    enc = learner.map
    lane_p, lane_e = np.asarray(frame.pursuer_lane), np.asarray(frame.evader_lane)
    d_NM = enc.route_distances(lane_p, lane_e)
    want = np.array([[enc.route[i, j].min() for j in lane_e] for i in lane_p], np.float32)
    np.testing.assert_array_equal(d_NM, want)
    assert d_NM.max() > d_NM.min()
    lp = torch.from_numpy(enc.loc(lane_p, np.asarray(frame.pursuer_pos)))[None]
    le = torch.from_numpy(enc.loc(lane_e, np.asarray(frame.evader_pos)))[None]
    bv = torch.from_numpy(np.asarray(frame.bv, np.float32))[None]
    cap = torch.zeros(1, 2, dtype=torch.bool)
    with torch.no_grad():
        f = cog.feature(cog.rt_code(learner.policy.rt_LL), bv)
        plain = cog.attention(lp, le, f, cap)
        biased = cog.attention(lp, le, f, cap, torch.from_numpy(d_NM)[None])
    torch.testing.assert_close(biased[0], plain[0] - 30.0 * torch.from_numpy(d_NM))
    frozen = cog.frozen(learner.policy.rt_LL)
    loc = torch.cat([lp[0], le[0]]).numpy()
    w = frozen.attention(loc, 3, f[0].numpy(), cap[0].numpy(), d_NM)
    np.testing.assert_allclose(w, biased[0].numpy(), rtol=1e-5, atol=1e-5)
    # and the policy's W_g is the biased one
    np.testing.assert_allclose(learner.policy.states(frame)[2].numpy(), w, rtol=1e-5, atol=1e-5)


def test_route_head_inputs_pair_each_turn_with_its_own_route_feature():
    from pepcrl_tools.agents.networks import route_head_inputs

    x = torch.tensor([[[1.0, 2.0, 0.1, 0.2, 0.3]]])  # (N=1, B=1, S=5): 2 shared, 3 route
    want = torch.tensor([
        [1.0, 2.0, 0.1, 1.0, 0.0, 0.0],
        [1.0, 2.0, 0.2, 0.0, 1.0, 0.0],
        [1.0, 2.0, 0.3, 0.0, 0.0, 1.0],
    ])  # fmt: skip
    torch.testing.assert_close(route_head_inputs(x), want[None])
    # rows of several agents and batch rows stay apart
    x2 = torch.arange(2 * 3 * 5, dtype=torch.float32).view(2, 3, 5)
    out = route_head_inputs(x2).view(2, 3, 3, 6)
    torch.testing.assert_close(out[1, 2, 0, :3], torch.tensor([25.0, 26.0, 27.0]))
    torch.testing.assert_close(out[0, 1, 2, :3], torch.tensor([5.0, 6.0, 9.0]))


def test_route_head_scores_each_turn_through_one_network(tiny, tmp_path):
    from pepcrl_tools.agents.networks import RouteHeadQNet, route_head_inputs

    torch.set_num_threads(1)
    learner = _learner(tiny, "pepcrl", route=True, head=True)
    q = learner.q_net
    assert isinstance(q, RouteHeadQNet) and q.sizes[-1] == 1
    n = learner.spec.n_pursuers
    x = torch.randn(n, 4, q.sizes[0] - 1, generator=torch.Generator().manual_seed(0))
    out = q(x)
    assert out.shape == (n, 4, 3)
    # turn a of agent i is agent i's network on [shared, route_a, e_a], by hand
    for i in range(n):
        w = [(wt[i], bt[i, 0]) for wt, bt in zip(q.weights, q.biases, strict=True)]
        for a in range(3):
            h = route_head_inputs(x)[i].view(4, 3, -1)[:, a]
            h = torch.relu(h @ w[0][0] + w[0][1]) @ w[1][0] + w[1][1]
            torch.testing.assert_close(out[i, :, a], h[:, 0])
    # a turn's score moves with its own route feature only
    y = x.clone()
    y[..., -1] += 1.0
    moved = (q(y) - out).abs().amax(dim=(0, 1))
    assert moved[2] > 0 and moved[0] == 0 and moved[1] == 0
    # acting: batched, per agent and reloaded agree
    res, frame = _episode_and_reset(tiny, learner)
    one, per = learner.policy.act(frame), learner.policy.act_per_agent(frame)
    np.testing.assert_allclose(one.q_values, per.q_values, atol=1e-6)
    learner.buffer.add_episode(res.arrays)
    learner.update(epoch=0)
    learner.save_checkpoint(tmp_path, 0)
    again = load_policy(tmp_path / "epoch_00000")
    np.testing.assert_array_equal(again.act(frame).q_values, learner.policy.act(frame).q_values)


def test_route_head_without_route_features_is_the_plain_head(tiny):
    from pepcrl_tools.agents.networks import RouteHeadQNet

    plain = _learner(tiny, "pepcrl", route=False, head=True).q_net
    assert not isinstance(plain, RouteHeadQNet) and plain.sizes[-1] == 3
    # and a run from before the field reads as the plain head
    assert DQNConfig.from_dict({"lr": 1e-3}).route_head is False
    assert DQNConfig().route_head is True
