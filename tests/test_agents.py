"""PEPCRL-MVP's learning parts on hand-computed cases and a counting fake world (no SUMO)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from pepcrl_tools.agents.buffer import GlobalBuffer
from pepcrl_tools.agents.checkpoint import deserialize_state, file_sha256, serialize_state
from pepcrl_tools.agents.config import (
    CognitionConfig,
    DQNConfig,
    PNConfig,
    TrainConfig,
)
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.networks import (
    CognitionNet,
    StackedQNet,
    select_targets,
    soft_update_,
    state_dim,
)
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner, load_policy
from pepcrl_tools.agents.priorities import (
    anneal_beta,
    annealed_probabilities,
    importance_weights,
    minmax_priorities,
    prioritized_sampling,
    reward_change,
)
from pepcrl_tools.agents.train import NullRecorder, run_episode, train
from pepcrl_tools.sim.config import Scenario
from pepcrl_tools.testing.fake_world import CountingFakeWorld

pytestmark = pytest.mark.usefixtures("one_torch_thread")


SMALL_COG = CognitionConfig(
    conv_channels=(4,), feature_hidden=16, feature_dim=8, n_heads=2, key_dim=4
)
SMALL_DQN = DQNConfig(hidden=(16, 16), batch_size=8, eps_decay_epochs=4)
SMALL_PN = PNConfig(hidden=16, embed_dim=8, theta_proj_dim=16, personal_set_size=3, k=2)


def small_train(algo: str = "pepcrl", **kw: Any) -> TrainConfig:
    args: dict[str, Any] = dict(algo=algo, epochs=5, max_cap=6, updates_per_epoch=3, seed=3)
    args.update(kw)
    return TrainConfig(**args)


def make_learner(algo: str = "pepcrl", **kw) -> tuple[PEPCRLLearner, CountingFakeWorld]:
    env = CountingFakeWorld(max_steps=12)
    spec = LearnerSpec(
        n_pursuers=env.scenario.n_pursuers,
        n_evaders=env.scenario.n_evaders,
        cognition=SMALL_COG,
        dqn=kw.pop("dqn", SMALL_DQN),
        pn=SMALL_PN,
        train=small_train(algo, **kw),
    )
    return PEPCRLLearner(spec, MapEncoding.from_network(env.network)), env


# ------------------------------------------------------------------ eq. 8-10, Δr
def test_eq8_minmax_priorities_hand_case():
    q = minmax_priorities(np.array([1.0, 3.0, 2.0]), zeta=0.1)
    np.testing.assert_allclose(q, [0.1, 1.1, 0.6])


def test_eq8_max_equals_min_is_uniform_not_nan():
    q = minmax_priorities(np.array([2.0, 2.0, 2.0]), zeta=0.1)
    np.testing.assert_allclose(q, [0.1, 0.1, 0.1])
    p, w = prioritized_sampling(np.array([2.0, 2.0, 2.0]), beta=0.7, zeta=0.1, lam=0.5, capacity=3)
    np.testing.assert_allclose(p, [1 / 3] * 3)
    np.testing.assert_allclose(w, [1.0] * 3)
    with pytest.raises(ValueError):
        minmax_priorities(np.array([1.0, np.nan]), zeta=0.1)


def test_eq9_annealed_probabilities_hand_case():
    q = np.array([0.1, 1.1, 0.6])
    np.testing.assert_allclose(annealed_probabilities(q, 1.0), q / 1.8)
    np.testing.assert_allclose(annealed_probabilities(q, 0.0), [1 / 3] * 3)
    r = np.sqrt(q)
    np.testing.assert_allclose(annealed_probabilities(q, 0.5), r / r.sum())
    # rows are agents: normalised along the last axis
    both = annealed_probabilities(np.stack([q, q[::-1]]), 1.0)
    np.testing.assert_allclose(both.sum(1), [1.0, 1.0])


def test_beta_annealing_linear_from_beta0_to_one():
    assert anneal_beta(0, 5, 0.01) == pytest.approx(0.01)
    assert anneal_beta(2, 5, 0.01) == pytest.approx(0.505)
    assert anneal_beta(4, 5, 0.01) == pytest.approx(1.0)
    assert anneal_beta(9, 5, 0.01) == pytest.approx(1.0)


def test_eq10_importance_weights_hand_case():
    p = np.array([0.1, 1.1, 0.6]) / 1.8
    w = importance_weights(p, capacity=3, lam=0.5)
    # (3 P_i)^-0.5 / max_j: the rarest entry gets 1
    np.testing.assert_allclose(w, [1.0, 11**-0.5, 6**-0.5])
    raw = (3 * p) ** -0.5
    np.testing.assert_allclose(w, raw / raw.max())
    np.testing.assert_allclose(importance_weights(np.full(4, 0.25), capacity=4, lam=0.5), 1.0)


def test_reward_change_against_k_epoch_mean():
    hist = [np.array([0.0, 0.0]), np.array([1.0, 1.0]), np.array([2.0, 4.0])]
    np.testing.assert_allclose(reward_change(np.array([1.0, 2.0]), hist, k=2), [-0.5, -0.5])
    np.testing.assert_allclose(reward_change(np.array([1.0, 2.0]), hist, k=5), [0.0, 1 / 3])
    np.testing.assert_allclose(reward_change(np.array([1.0, 2.0]), [], k=2), [1.0, 2.0])


# ------------------------------------------------------------------ networks
def test_soft_update_eq19():
    g = torch.Generator().manual_seed(0)
    online = StackedQNet(n_agents=2, in_dim=3, hidden=(4,), generator=g)
    target = StackedQNet(n_agents=2, in_dim=3, hidden=(4,), generator=g)
    before = [p.detach().clone() for p in target.parameters()]
    soft_update_(target, online, 0.1)
    for p_t, p_o, p_b in zip(target.parameters(), online.parameters(), before, strict=True):
        torch.testing.assert_close(p_t, 0.1 * p_o + 0.9 * p_b)
    with torch.no_grad():
        for p in target.parameters():
            p.fill_(1.0)
        for p in online.parameters():
            p.fill_(2.0)
    soft_update_(target, online, 0.25)
    for p in target.parameters():
        torch.testing.assert_close(p, torch.full_like(p, 1.25))


def test_shapes_of_feature_attention_and_q_values():
    n, m, lanes, b = 3, 2, 12, 5
    enc = MapEncoding.from_network(CountingFakeWorld().network)
    cog = CognitionNet(
        n_lanes=lanes,
        loc_dim=enc.loc_dim,
        n_evaders=m,
        cfg=SMALL_COG,
        generator=torch.Generator().manual_seed(1),
    )
    code = cog.rt_code(torch.from_numpy(enc.rt))
    feature_BD = cog.feature(code, torch.rand(b, lanes))
    assert feature_BD.shape == (b, SMALL_COG.feature_dim)
    captured_BM = torch.zeros(b, m, dtype=torch.bool)
    captured_BM[0, 1] = True
    captured_BM[1, :] = True
    attn_BNM = cog.attention(
        torch.rand(b, n, enc.loc_dim), torch.rand(b, m, enc.loc_dim), feature_BD, captured_BM
    )
    assert attn_BNM.shape == (b, n, m)
    assert torch.isfinite(attn_BNM).all()
    assert (attn_BNM[0, :, 1] == 0).all() and (attn_BNM[1] == 0).all()
    tgt0 = select_targets(attn_BNM[0].detach().numpy(), captured_BM[0].numpy())
    tgt1 = select_targets(attn_BNM[1].detach().numpy(), captured_BM[1].numpy())
    assert (tgt0 != 1).all() and (tgt1 == -1).all()
    q = StackedQNet(
        n_agents=n,
        in_dim=state_dim(enc.loc_dim, 8, m),
        hidden=(16,),
        generator=torch.Generator().manual_seed(2),
    )
    q_values_NBA = q(torch.rand(n, b, state_dim(enc.loc_dim, 8, m)))
    assert q_values_NBA.shape == (n, b, 3)
    # the Q head is linear: no softmax, rows need not sum to 1
    assert not torch.allclose(q_values_NBA.sum(-1), torch.ones(n, b))


def test_policy_decision_shapes_and_batched_equals_per_agent():
    learner, env = make_learner()
    frame = env.reset(seed=5)
    for _ in range(3):
        frame = env.step(np.ones(3, np.int64), np.zeros(3, np.int64))
    pol = learner.policy
    d = pol.act(frame)
    assert d.actions.shape == (3,) and d.targets.shape == (3,)
    assert d.q_values.shape == (3, 3) and d.attention.shape == (3, 2)
    assert d.feature.shape == (SMALL_COG.feature_dim,)
    ref = pol.act_per_agent(frame)
    np.testing.assert_allclose(d.q_values, ref.q_values, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(d.actions, ref.actions)
    # each agent's own network differs (no parameter sharing)
    assert not np.allclose(d.q_values[0], d.q_values[1])


def test_act_never_changes_training_state():
    learner, env = make_learner()
    frame = env.reset(seed=1)
    before = [p.detach().clone() for p in learner.q_net.parameters()]
    a1 = learner.policy.act(frame)
    a2 = learner.policy.act(frame)
    np.testing.assert_array_equal(a1.q_values, a2.q_values)
    for p, b in zip(learner.q_net.parameters(), before, strict=True):
        assert torch.equal(p, b)
    assert len(learner.buffer) == 0


def test_b_mvp_targets_nearest_with_one_hot_attention():
    learner, env = make_learner("b-mvp")
    frame = env.reset(seed=2)
    d = learner.policy.act(frame)
    dist = np.linalg.norm(frame.pursuer_xy[:, None] - frame.evader_xy[None], axis=2)
    np.testing.assert_array_equal(d.targets, dist.argmin(1))
    np.testing.assert_array_equal(d.attention, np.eye(2, dtype=np.float32)[d.targets])


def test_dqn_update_lowers_td_loss_on_fixed_batch():
    learner, env = make_learner(dqn=DQNConfig(hidden=(16, 16), batch_size=8, lr=3e-3, tau=0.001))
    res = run_episode(env, learner.policy, seed=4, epsilon=1.0, rngs=learner.explore_rngs(0, 0))
    learner.buffer.add_episode(res.arrays)
    n, bsz = 3, 8
    rng = np.random.default_rng(0)
    pos = np.repeat(np.arange(n), bsz)  # agent n trains on entry n
    t = rng.integers(learner.buffer.entry_lengths()[pos])
    batch = learner.buffer.gather(pos, t)
    w = torch.ones(n, bsz)
    loss0, _ = learner.td_loss(batch, w, grad=False)
    for _ in range(40):
        learner.gradient_step(batch, w)
    loss1, _ = learner.td_loss(batch, w, grad=False)
    assert (loss1.numpy() < loss0.numpy()).all(), (loss0, loss1)


def test_terminated_masks_bootstrap_truncated_does_not():
    learner, env = make_learner(dqn=DQNConfig(hidden=(8,), batch_size=1, gamma=0.9))
    res = run_episode(env, learner.policy, seed=4, epsilon=0.0)
    learner.buffer.add_episode(res.arrays)
    batch = learner.buffer.gather(np.arange(3), np.zeros(3, np.int64))
    import dataclasses

    term = dataclasses.replace(batch, terminated=np.ones(3, bool))
    live = dataclasses.replace(batch, terminated=np.zeros(3, bool))
    w = torch.ones(3, 1)
    l_term, d_term = learner.td_loss(term, w, grad=False)
    l_live, d_live = learner.td_loss(live, w, grad=False)
    s = learner._batch_states(batch, next_state=False, grad=False)
    q_sa = learner.q_net(s.view(3, 1, -1)).gather(2, torch.from_numpy(batch.action).view(3, 1, 1))
    scaled = torch.from_numpy(batch.reward) * learner.spec.dqn.reward_scale
    torch.testing.assert_close(d_term.view(-1), scaled - q_sa.view(-1))
    assert not torch.allclose(d_term, d_live)


# ------------------------------------------------------------------ G and the PN
def test_buffer_holds_entries_compactly_and_evicts_oldest():
    learner, env = make_learner()
    buf = GlobalBuffer(4)
    ids = []
    for s in range(3):
        res = run_episode(env, learner.policy, seed=s)
        ids += buf.add_episode(res.arrays)
        for arr in vars(res.arrays).values():
            assert arr.shape[-2:] != (12, 12), "RT must never be stored per step"
    assert len(buf) == 4 and buf.full
    np.testing.assert_array_equal(buf.entry_ids(), ids[-4:])
    assert len(buf._episodes) == 2  # the first episode's arrays left with its last entry


def test_pn_scores_all_of_g_for_all_agents_in_one_call():
    learner, env = make_learner()
    for s in range(2):
        learner.buffer.add_episode(run_episode(env, learner.policy, seed=s).arrays)
    scores = learner.score_buffer()
    assert scores.shape == (3, 6) and np.isfinite(scores).all()
    # the PN depends on θ_n: different agents score the same entry differently
    assert not np.allclose(scores[0], scores[1])
    n_pn = learner.pn.n_trainable
    assert n_pn < 50_000


# ------------------------------------------------------------------ Algorithm 2
@pytest.mark.parametrize("algo", ["pepcrl", "a-mvp", "b-mvp"])
def test_train_runs_algorithm_2_end_to_end(algo, tmp_path: Path):
    calls: dict[str, int] = {}

    class Counting(NullRecorder):
        def __getattribute__(self, name):
            if name.startswith("on_"):
                calls[name] = calls.get(name, 0) + 1
            return object.__getattribute__(self, name)

    worlds: list[CountingFakeWorld] = []

    def factory():
        worlds.append(CountingFakeWorld(max_steps=12))
        return worlds[-1]

    tc = small_train(algo, eval_every=2, eval_episodes=1)
    res = train(
        factory,
        train_cfg=tc,
        dqn_cfg=SMALL_DQN,
        pn_cfg=SMALL_PN,
        cognition_cfg=SMALL_COG,
        recorder=Counting(),
        checkpoint_dir=tmp_path,
    )
    learner = res.learner
    n, g = 3, tc.max_cap
    # G fills after two epochs (3 entries each): Algorithm 1 runs from epoch 2 on
    assert [u.epoch for u in res.updates] == [2, 3, 4]
    for u in res.updates:
        assert u.pn_scores.shape == (n, g) and u.probabilities.shape == (n, g)
        assert u.is_weights.shape == (n, g) and u.chosen_ids.shape == (
            n,
            SMALL_PN.personal_set_size,
        )
        np.testing.assert_allclose(u.probabilities.sum(1), 1.0)
        assert np.isin(u.chosen_ids, u.entry_ids).all()
        assert u.dqn_loss.shape == (n,) and np.isfinite(u.dqn_loss).all()
        assert u.beta == pytest.approx(anneal_beta(u.epoch, tc.epochs, SMALL_PN.beta0))
        assert u.epsilon == pytest.approx(SMALL_DQN.epsilon(u.epoch))
        if algo == "a-mvp":
            assert np.isnan(u.pn_scores).all()
            np.testing.assert_allclose(u.probabilities, 1.0 / g)
            np.testing.assert_allclose(u.is_weights, 1.0)
        else:
            assert np.isfinite(u.pn_scores).all()
            # eq. 10 normalised by the expected weight under P (PNConfig.is_normalization)
            assert np.allclose((u.probabilities * u.is_weights).sum(1), 1.0)
    if algo == "a-mvp":
        assert res.pn_updates == []
    else:
        assert [p.epoch for p in res.pn_updates] == [2, 3, 4]
        for p in res.pn_updates:
            e = p.epoch
            base = res.epoch_rewards[max(0, e - SMALL_PN.k) : e].mean(0)
            np.testing.assert_allclose(p.delta_r, res.epoch_rewards[e] - base)
            assert np.isfinite(p.loss) and p.predictions.shape == (n, SMALL_PN.personal_set_size)
    # evaluation episodes never enter G: entries were made by the 5 train episodes only
    assert learner.buffer._next_entry == tc.epochs * n
    assert worlds[0].resets == tc.epochs + 2
    assert calls["on_update"] == 3 and calls["on_episode_start"] == tc.epochs + 2
    assert calls["on_checkpoint"] == len(res.checkpoints[-1][1])


def test_same_seed_same_checkpoint_hashes(tmp_path: Path):
    def run(seed: int, out: Path):
        tc = small_train("pepcrl", seed=seed, epochs=4)
        res = train(
            lambda: CountingFakeWorld(max_steps=10),
            train_cfg=tc,
            dqn_cfg=SMALL_DQN,
            pn_cfg=SMALL_PN,
            cognition_cfg=SMALL_COG,
            checkpoint_dir=out,
        )
        return [(a, h) for a, h, _ in res.checkpoints[-1][1]], res.checkpoints[-1][1]

    a, entries = run(11, tmp_path / "a")
    b, _ = run(11, tmp_path / "b")
    c, _ = run(12, tmp_path / "c")
    assert a == b
    assert [h for _, h in a] != [h for _, h in c]
    assert [x for x, _ in a] == ["pursuer_0", "pursuer_1", "pursuer_2", "cognition", "pn"]
    for _, sha, path in entries:
        assert file_sha256(path) == sha


def test_load_policy_reproduces_the_trained_policy(tmp_path: Path):
    tc = small_train("pepcrl", epochs=4)
    res = train(
        lambda: CountingFakeWorld(max_steps=10),
        train_cfg=tc,
        dqn_cfg=SMALL_DQN,
        pn_cfg=SMALL_PN,
        cognition_cfg=SMALL_COG,
        checkpoint_dir=tmp_path,
    )
    folder = res.checkpoints[-1][1][0].path.parent
    pol = load_policy(folder)
    frame = CountingFakeWorld().reset(seed=9)
    want = res.learner.policy.act(frame)
    got = pol.act(frame)
    np.testing.assert_array_equal(got.q_values, want.q_values)
    np.testing.assert_array_equal(got.attention, want.attention)


def test_checkpoint_bytes_round_trip():
    t = {"b": torch.arange(6, dtype=torch.float32).view(2, 3), "a": np.array([1, 2], np.int16)}
    data = serialize_state(t, {"x": 1})
    assert data == serialize_state(dict(reversed(list(t.items()))), {"x": 1})
    back, meta = deserialize_state(data)
    assert meta == {"x": 1}
    torch.testing.assert_close(back["b"], t["b"])
    assert back["a"].tolist() == [1, 2]


def test_configs_round_trip_and_reject_unknown_algo():
    for cfg in (CognitionConfig(), DQNConfig(), PNConfig(), TrainConfig(algo="b-mvp")):
        assert type(cfg).from_dict(cfg.to_dict()) == cfg
    spec = LearnerSpec(n_pursuers=3, n_evaders=2)
    assert LearnerSpec.from_dict(spec.to_dict()) == spec
    from pepcrl_tools.sim.config import ConfigError

    with pytest.raises(ConfigError):
        TrainConfig(algo="qmix")  # type: ignore[arg-type]
    assert Scenario(n_pursuers=3, n_evaders=2).name == "P3-E2"


def test_bench_decide_runs_and_checks_equivalence():
    from pepcrl_tools.bench.decide import run

    (fig,) = run(pursuers=(4,), n_lanes=20, repeats=10)
    assert fig.n_pursuers == 4 and fig.n_evaders == 1
    assert fig.batched_us > 0 and fig.per_agent_us > 0 and fig.q_batched_us > 0


def test_replay_from_logged_episodes_reproduces_checkpoints(tmp_path: Path):
    from pepcrl_tools.agents.buffer import EpisodeBuilder
    from pepcrl_tools.agents.offline import EpochLog, first_divergence, replay

    class Logger(NullRecorder):
        def __init__(self):
            self.episodes: list[tuple[Any, list]] = []

        def on_episode_start(self, meta):
            self.episodes.append((meta, []))

        def on_step(self, frame, decision):
            self.episodes[-1][1].append((frame, decision.actions.copy(), decision.targets.copy()))

    log = Logger()
    tc = small_train("pepcrl", epochs=5, eval_every=2, eval_episodes=1)
    online = train(
        lambda: CountingFakeWorld(max_steps=10),
        train_cfg=tc,
        dqn_cfg=SMALL_DQN,
        pn_cfg=SMALL_PN,
        cognition_cfg=SMALL_COG,
        recorder=log,
        checkpoint_dir=tmp_path / "online",
    )
    spec = online.learner.spec
    enc = MapEncoding.from_network(CountingFakeWorld().network)
    by_epoch: dict[int, list] = {}
    for meta, steps in log.episodes:
        if meta.kind != "train":
            continue
        b = EpisodeBuilder(enc)
        for frame, actions, targets in steps:
            b.add(frame, actions, targets)
        by_epoch.setdefault(meta.epoch, []).append(b.finish())
    logs = [EpochLog(epoch=e, episodes=eps) for e, eps in sorted(by_epoch.items())]
    again = replay(spec, enc, logs, checkpoint_dir=tmp_path / "replay", checkpoint_epochs=[4])
    assert first_divergence(online.updates, again.updates) is None
    want = [(a, h) for a, h, _ in online.checkpoints[-1][1]]
    got = [(a, h) for a, h, _ in again.checkpoints[-1][1]]
    assert want == got
    # a different episode order diverges at the first update that sees it
    swapped = (
        logs[:1]
        + [
            EpochLog(epoch=1, episodes=logs[2].episodes),
            EpochLog(epoch=2, episodes=logs[1].episodes),
        ]
        + logs[3:]
    )
    other = replay(spec, enc, swapped)
    assert first_divergence(online.updates, other.updates) == 0


def test_single_frame_inference_path_matches_batched_cognition():
    import dataclasses

    learner, env = make_learner(dqn=dataclasses.replace(SMALL_DQN, decision="step"))
    cog = learner.cognition
    code = cog.rt_code(learner.policy.rt_LL)
    gen = torch.Generator().manual_seed(0)
    lp, le = torch.rand(3, 5, generator=gen), torch.rand(2, 5, generator=gen)
    bv = torch.rand(12, generator=gen) * 10
    frozen = cog.frozen(learner.policy.rt_LL)
    with torch.no_grad():
        f1 = torch.from_numpy(frozen.feature(bv.numpy()))
        torch.testing.assert_close(f1, cog.feature(code, bv[None])[0])
        for cap in ([False, False], [True, False], [True, True]):
            c = torch.tensor(cap)
            loc = torch.cat([lp, le]).numpy()
            w1 = torch.from_numpy(frozen.attention(loc, 3, f1.numpy(), c.numpy()))
            torch.testing.assert_close(w1, cog.attention(lp[None], le[None], f1[None], c[None])[0])
            want = [
                -1 if all(cap) else max((j for j in range(2) if not cap[j]), key=lambda j: w1[i, j])
                for i in range(3)
            ]
            np.testing.assert_array_equal(select_targets(w1.numpy(), c.numpy()), want)
    # and the policy's states equal the learner's training-time states for the same step
    res = run_episode(env, learner.policy, seed=6)
    learner.buffer.add_episode(res.arrays)
    frame = env.reset(seed=6)
    s_NS = learner.policy.states(frame)[0]
    batch = learner.buffer.gather(np.arange(3), np.zeros(3, np.int64))
    torch.testing.assert_close(learner._batch_states(batch, next_state=False, grad=False), s_NS)


# ------------------------------------------------------------ decision segments
def _toy_episode(lanes: list[list[int]], rewards: list[list[float]], terminated_last: bool):
    from pepcrl_tools.agents.buffer import EpisodeArrays

    lane = np.array(lanes, np.int32)  # (T+1, N)
    t1, n = lane.shape
    acts = (np.arange((t1 - 1) * n).reshape(t1 - 1, n) % 3).astype(np.int8)
    term = np.zeros(t1 - 1, bool)
    term[-1] = terminated_last
    return EpisodeArrays(
        loc_p=np.zeros((t1, n, 2), np.float32),
        loc_e=np.zeros((t1, 1, 2), np.float32),
        bv=np.zeros((t1, 3), np.int16),
        captured=np.zeros((t1, 1), bool),
        targets=np.zeros((t1, n), np.int16),
        actions=acts,
        rewards=np.array(rewards, np.float32),
        terminated=term,
        lane_p=lane,
    )


def test_lane_segments_sum_rewards_and_take_the_junction_action():
    from pepcrl_tools.agents.buffer import decision_segments

    # one pursuer: lane 4 for frames 0-2, lane 7 for frames 3-4, lane 1 at frame 5 (= T)
    ep = _toy_episode([[4], [4], [4], [7], [7], [1]], [[1], [2], [3], [10], [20]], True)
    seg = decision_segments(ep, 0, "lane")
    np.testing.assert_array_equal(seg.start, [0, 3])
    np.testing.assert_array_equal(seg.end, [3, 5])
    np.testing.assert_array_equal(seg.reward, [6.0, 30.0])
    # the action on each segment's last step (steps 2 and 4): 2 % 3 and 4 % 3
    np.testing.assert_array_equal(seg.action, [2, 1])
    assert decision_segments(ep, 0, "junction").start.tolist() != seg.start.tolist()
    np.testing.assert_array_equal(seg.terminated, [False, True])
    # junction: from the last frame before each lane change (2 and 4) to the next one
    junction = decision_segments(ep, 0, "junction")
    np.testing.assert_array_equal(junction.start, [2, 4])
    np.testing.assert_array_equal(junction.end, [4, 5])
    np.testing.assert_array_equal(junction.reward, [13.0, 20.0])
    np.testing.assert_array_equal(junction.action, [2, 1])  # actions on frames 2 and 4
    np.testing.assert_array_equal(junction.terminated, [False, True])
    stuck = _toy_episode([[3], [3], [3]], [[1], [2]], False)
    np.testing.assert_array_equal(decision_segments(stuck, 0, "junction").start, [1])
    step = decision_segments(ep, 0, "step")
    np.testing.assert_array_equal(step.start, np.arange(5))
    np.testing.assert_array_equal(step.reward, [1, 2, 3, 10, 20])


def test_buffer_gathers_segment_transitions_from_segment_start_to_end():
    ep = _toy_episode([[4, 0], [4, 0], [5, 0], [5, 2]], [[1, 1], [2, 2], [3, 3]], False)
    ep.loc_p[:, :, 0] = np.arange(4)[:, None]  # loc encodes the frame index
    buf = GlobalBuffer(4, decision="lane")
    buf.add_episode(ep)
    np.testing.assert_array_equal(buf.entry_lengths(), [2, 1])
    b = buf.gather(np.array([0, 0, 1]), np.array([0, 1, 0]))
    np.testing.assert_array_equal(b.loc_p[:, 0, 0], [0, 2, 0])
    np.testing.assert_array_equal(b.next_loc_p[:, 0, 0], [2, 3, 3])
    np.testing.assert_array_equal(b.reward, [3.0, 3.0, 6.0])
    # each transition's length in steps, end - start: what γ^K is raised to
    np.testing.assert_array_equal(b.next_loc_p[:, 0, 0] - b.loc_p[:, 0, 0], [2, 1, 3])
    np.testing.assert_array_equal(b.duration, [2, 1, 3])
    assert buf.pn_features()[0].shape[0] == 3



def test_pn_features_hold_the_targets_loc_even_for_evader_0_and_zeros_for_none():
    """The PN's transition features [loc_n, loc_target, one-hot a, r·scale, terminated]:
    a pursuer targeting evader 0 sees evader 0's loc (index 0 is a target, not "none"),
    one with no target (-1) sees zeros, and the reward is scaled by ``reward_scale``."""
    from pepcrl_tools.agents.buffer import decision_segments, pn_transition_features

    ep = _toy_episode([[4, 4], [5, 5], [6, 6]], [[1, 1], [2, 2]], False)
    ep.loc_e[:, 0] = [[0.25, 0.75]] * 3
    ep.loc_p[:, :, 0] = 0.5
    ep.targets[:, 1] = -1  # pursuer 1 targets no one; pursuer 0 evader 0
    for agent, want in ((0, [0.25, 0.75]), (1, [0.0, 0.0])):
        seg = decision_segments(ep, agent, "step")
        f = pn_transition_features(ep, agent, seg, reward_scale=0.5)
        np.testing.assert_array_equal(f[:, 0:2], [[0.5, 0.0]] * len(seg.start))
        np.testing.assert_array_equal(f[:, 2:4], [want] * len(seg.start))
        np.testing.assert_array_equal(f[:, 4:7], np.eye(3)[seg.action.astype(int)])
        np.testing.assert_allclose(f[:, 7], seg.reward * 0.5)
        np.testing.assert_array_equal(f[:, 8], seg.terminated)


def test_lane_decisions_hold_the_turn_until_the_next_lane():
    """A pursuer decides afresh on entering a lane and holds its turn until the next one;
    a fresh decision explores with probability ε (0.5 here) from the pursuer's own RNG
    (a uniform, then the turn), a held one draws nothing."""
    learner, env = make_learner(dqn=DQNConfig(hidden=(16, 16), decision="lane"))
    pol = learner.policy
    frame = env.reset(seed=3)
    pol.reset()
    rngs = learner.explore_rngs(0, 0)
    twins = learner.explore_rngs(0, 0)
    prev_lane, prev_act = None, None
    fresh_seen = held_seen = explored_seen = greedy_seen = 0
    for _ in range(30):
        d = pol.act(frame, epsilon=0.5, rngs=rngs)
        assert d.q_values is not None
        for n in np.flatnonzero(d.fresh):
            if twins[n].random() < 0.5:
                assert d.explored[n] and d.actions[n] == int(twins[n].integers(3))
                explored_seen += 1
            else:
                assert not d.explored[n] and d.actions[n] == int(d.q_values[n].argmax())
                greedy_seen += 1
        if prev_lane is not None:
            same = frame.pursuer_lane == prev_lane
            np.testing.assert_array_equal(d.fresh, ~same)
            np.testing.assert_array_equal(d.actions[same], prev_act[same])
            assert not d.explored[same].any()
            held_seen += int(same.sum())
        fresh_seen += int(d.fresh.sum())
        prev_lane, prev_act = frame.pursuer_lane.copy(), d.actions.copy()
        if frame.terminated or frame.truncated:
            break
        frame = env.step(d.actions, d.targets)
    assert fresh_seen > 3 and held_seen > 3 and explored_seen > 2 and greedy_seen > 2


def test_old_dqn_configs_read_as_per_step_unscaled():
    d = DQNConfig().to_dict()
    del d["decision"], d["reward_scale"]
    old = DQNConfig.from_dict(d)
    assert (old.decision, old.reward_scale) == ("step", 1.0)
    assert old.to_dict() == d  # written back as read: a replayed checkpoint keeps its bytes
    assert DQNConfig.from_dict(DQNConfig().to_dict()) == DQNConfig()
    cog = CognitionConfig().to_dict()
    del cog["target_loss_weight"]
    assert CognitionConfig.from_dict(cog).target_loss_weight == 0.0


def test_target_loss_is_cross_entropy_toward_the_best_valued_evader():
    learner, env = make_learner()
    res = run_episode(env, learner.policy, seed=5, epsilon=1.0, rngs=learner.explore_rngs(0, 0))
    learner.buffer.add_episode(res.arrays)
    n, bsz = 3, 4
    pos = np.repeat(np.arange(n), bsz)
    t = np.random.default_rng(1).integers(learner.buffer.entry_lengths()[pos])
    batch = learner.buffer.gather(pos, t)
    s, w, le, cap = learner._batch_cognition(batch, next_state=False, grad=True)
    loss_N = learner.target_loss(s, w, le, cap)
    d, m = le.shape[2], le.shape[1]
    want = np.zeros(n)
    with torch.no_grad():
        for r in range(n * bsz):
            agent = r // bsz
            v = []
            for j in range(m):
                x = s[r].clone()
                x[d : 2 * d] = le[r, j]
                q = learner.q_target(x.expand(n, 1, -1))[agent, 0]
                v.append(-np.inf if cap[r, j] else float(q.max()))
            if cap[r].all():
                continue
            logits = np.where(cap[r].numpy(), -np.inf, w[r].numpy().astype(np.float64))
            logp = logits - np.log(np.exp(logits - logits.max()).sum()) - logits.max()
            want[agent] -= logp[int(np.argmax(v))] / bsz
    np.testing.assert_allclose(loss_N.detach().numpy(), want, rtol=1e-4, atol=1e-5)
    loss_N.sum().backward()
    assert learner.cognition.psi.weight.grad is not None
    assert all(p.grad is None for p in learner.q_net.parameters())


def test_algorithm_1_starts_at_learn_start_before_g_is_full():
    from pepcrl_tools.agents.train import Algorithm2

    for learn_start, want in ((0, [False, False, True]), (2, [False, True, True])):
        learner, env = make_learner(max_cap=6, learn_start=learn_start)
        alg = Algorithm2(learner)
        ran = []
        for epoch in range(3):  # 3 pursuers, one episode per epoch: 0, 3, 6 entries
            ran.append(alg.begin_epoch(epoch) is not None)
            ep = run_episode(env, learner.policy, seed=epoch).arrays
            alg.end_epoch(epoch, [ep])
        assert ran == want, (learn_start, ran)
        assert learner.buffer.full


def test_algorithm_2_r_n_is_the_epochs_per_step_reward_and_delta_r_its_rise(monkeypatch):
    """Algorithm 2 lines 21-26: r_n is each pursuer's reward summed over the epoch's
    episodes over their steps together; once Algorithm 1 has run in the epoch, the PN is
    told r_n and the mean of the last k epochs' r_n (zeros before any), and every
    epoch's r_n joins that history; an epoch without an update tells the PN nothing."""
    from pepcrl_tools.agents.train import Algorithm2

    learner, env = make_learner(max_cap=6)
    calls: list[tuple[np.ndarray, np.ndarray]] = []
    monkeypatch.setattr(learner, "update_pn", lambda r, base, **kw: calls.append((r, base)))
    alg = Algorithm2(learner)
    history, unequal, updates = [], 0, []
    for epoch in range(5):  # 3 pursuers, two episodes an epoch: G (6) is full from epoch 1
        updated = alg.begin_epoch(epoch) is not None
        updates.append(updated)
        eps = [run_episode(env, learner.policy, seed=10 * epoch + i).arrays for i in range(2)]
        r_n, _ = alg.end_epoch(epoch, eps)
        steps = [e.n_steps for e in eps]
        want = sum(e.rewards.sum(0, dtype=np.float64) for e in eps) / sum(steps)
        np.testing.assert_allclose(r_n, want, rtol=1e-12)
        unequal += steps[0] != steps[1]  # pooled over steps, not a mean of episode means
        if updated:
            got_r, got_base = calls.pop()
            base = np.mean(history[-2:], axis=0) if history else np.zeros(3)
            np.testing.assert_allclose(got_r, want, rtol=1e-12)
            np.testing.assert_allclose(got_base, base, rtol=1e-12)
        assert not calls
        history.append(want)
        assert len(alg.history) == epoch + 1
    assert unequal and not np.allclose(history[-1], history[-2])
    assert updates == [False, True, True, True, True]


def test_only_the_pursuers_that_entered_a_new_lane_decide_afresh():
    """decision 'lane', one pursuer on a new lane and the others where they were: the
    newcomer takes its greedy turn, the others keep the turn they hold."""
    learner, env = make_learner(dqn=DQNConfig(hidden=(16, 16), decision="lane"))
    pol = learner.policy
    pol.reset()
    first = pol.act(env.reset(seed=3))
    frame = env.step(first.actions, first.targets)
    greedy = int(pol.act(frame).q_values[0].argmax())  # the network's turn for pursuer 0
    held = (greedy + 1) % 3
    pol._held_lane = frame.pursuer_lane.copy()  # as if the others had just decided here,
    pol._held_lane[0] = (frame.pursuer_lane[0] + 1) % env.network.n_lanes  # 0 elsewhere
    pol._held_action = np.full(3, held, np.int64)
    d = pol.act(frame)
    assert d.fresh.tolist() == [True, False, False]
    assert d.actions.tolist() == [greedy, held, held]
