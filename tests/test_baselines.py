"""The paper's baselines (issue 13) on hand-computed cases and a counting fake world."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from spies import spy

from pepcrl_tools.agents import registry
from pepcrl_tools.agents.buffer import EpisodeBuilder
from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.offline import EpochLog, replay
from pepcrl_tools.agents.pepcrl import LearnerSpec
from pepcrl_tools.agents.train import NullRecorder, run_episode, train
from pepcrl_tools.testing.fake_world import CountingFakeWorld

ALGOS = tuple(registry.BASELINES)


def only_in_default(keep: str) -> list:
    """ALGOS with all but ``keep`` marked slow (a check whose cases cost seconds each)."""
    return [a if a == keep else pytest.param(a, marks=pytest.mark.slow) for a in ALGOS]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


SMALL_COG = CognitionConfig(conv_channels=(4,), feature_hidden=16, feature_dim=8)
SMALL_DQN = DQNConfig(hidden=(16, 16), batch_size=8, eps_decay_epochs=4)


def small_spec(
    algo: str,
    env: CountingFakeWorld,
    *,
    algo_cfg: Any = None,
    dqn_kw: dict[str, Any] | None = None,
    **train_kw: Any,
):
    args: dict[str, Any] = dict(algo=algo, epochs=3, max_cap=6, updates_per_epoch=3, seed=3)
    args.update(train_kw)
    base = LearnerSpec(
        n_pursuers=env.scenario.n_pursuers,
        n_evaders=env.scenario.n_evaders,
        cognition=SMALL_COG,
        dqn=dataclasses.replace(
            SMALL_DQN, **{**registry.dqn_defaults(algo), "batch_size": 8, **(dqn_kw or {})}
        ),
        pn=PNConfig(),
        train=TrainConfig(**args),
    )
    return registry.make_spec(base, algo_cfg)


def filled_learner(
    algo: str,
    *,
    episodes: int = 2,
    algo_cfg: Any = None,
    dqn_kw: dict[str, Any] | None = None,
    **train_kw: Any,
):
    """A fresh learner on the fake world with ``episodes`` exploring episodes in G."""
    env = CountingFakeWorld(max_steps=14)
    spec = small_spec(algo, env, algo_cfg=algo_cfg, dqn_kw=dqn_kw, **train_kw)
    learner = registry.make_learner(spec, MapEncoding.from_network(env.network))
    for i in range(episodes):
        res = run_episode(env, learner.policy, seed=i, epsilon=1.0, rngs=learner.explore_rngs(0, i))
        learner.buffer.add_episode(res.arrays)
    return learner, env


class _Collect(NullRecorder):
    """Keeps each training episode's arrays, built as run_episode builds them."""

    def __init__(self, map_enc: MapEncoding) -> None:
        self.map = map_enc
        self.epochs: dict[int, list[Any]] = {}
        self._builder: EpisodeBuilder | None = None
        self._epoch = -1

    def on_episode_start(self, meta) -> None:
        self._builder = EpisodeBuilder(self.map) if meta.kind == "train" else None
        self._epoch = meta.epoch

    def on_step(self, frame, decision) -> None:
        if self._builder is not None:
            self._builder.add(frame, decision.actions, decision.targets)

    def on_episode_end(self, summary) -> None:
        if self._builder is not None:
            self.epochs.setdefault(self._epoch, []).append(self._builder.finish())


def _train(algo: str, tmp: Path):
    env = CountingFakeWorld(max_steps=14)
    spec = small_spec(
        algo, env, eval_every=1, eval_episodes=1, episodes_per_epoch=2, checkpoint_every=1
    )
    rec = _Collect(MapEncoding.from_network(env.network))
    res = train(
        lambda: CountingFakeWorld(max_steps=14), train_cfg=spec.train, dqn_cfg=spec.dqn,
        pn_cfg=spec.pn, cognition_cfg=spec.cognition, algo_cfg=spec.algo_cfg, recorder=rec,
        checkpoint_dir=tmp,
    )  # fmt: skip
    return res, rec, spec, MapEncoding.from_network(env.network)


# ------------------------------------------------------------------- every baseline
@pytest.mark.parametrize("algo", ALGOS)
def test_training_is_deterministic_and_replays_bit_for_bit(algo, tmp_path):
    res, rec, spec, map_enc = _train(algo, tmp_path / "a")
    res2, _, _, _ = _train(algo, tmp_path / "b")
    hashes = [[e.sha256 for e in es] for _, es in res.checkpoints]
    assert hashes == [[e.sha256 for e in es] for _, es in res2.checkpoints]
    assert len(res.updates) == 2 and all(u.gradient_steps > 0 for u in res.updates)
    assert all(np.isfinite(u.dqn_loss).all() for u in res.updates)
    logs = [EpochLog(epoch=e, episodes=rec.epochs[e]) for e in sorted(rec.epochs)]
    rep = replay(spec, map_enc, logs, checkpoint_dir=tmp_path / "r", checkpoint_epochs={0, 1, 2})
    assert [[e.sha256 for e in es] for _, es in rep.checkpoints] == hashes
    # and the weights did move: the last checkpoint differs from the first
    assert hashes[0] != hashes[-1]


@pytest.mark.parametrize("algo", ALGOS)
def test_checkpoint_reloads_the_same_greedy_policy(algo, tmp_path):
    learner, env = filled_learner(algo)
    learner.update(1, epsilon=0.1)
    entries = learner.save_checkpoint(tmp_path, 1)
    assert {e.agent for e in entries} >= {"cognition"}
    policy = registry.load_policy(tmp_path / "epoch_00001")
    frame = env.reset(5)
    learner.policy.reset(5)  # a new episode (T3OMVP's history starts again)
    policy.reset(5)
    for _ in range(4):
        a, b = learner.policy.act(frame), policy.act(frame)
        np.testing.assert_array_equal(a.actions, b.actions)
        for key in ("q_values", "action_probs", "values"):
            x, y = getattr(a, key), getattr(b, key)
            assert (x is None) == (y is None)
            if x is not None:
                np.testing.assert_array_equal(x, y)
        frame = env.step(a.actions, a.targets)


@pytest.mark.parametrize("algo", ALGOS)
def test_batched_decision_equals_the_per_agent_loop(algo):
    learner, env = filled_learner(algo, episodes=1)
    frame = env.reset(2)
    learner.policy.reset(2)
    for _ in range(3):
        frame = env.step(np.ones(3, np.int64), np.zeros(3, np.int64))
    a, b = learner.policy.act(frame), learner.policy.act_per_agent(frame)
    np.testing.assert_array_equal(a.actions, b.actions)
    for key in ("q_values", "action_probs", "values"):
        x, y = getattr(a, key), getattr(b, key)
        assert (x is None) == (y is None)
        if x is not None:
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5)
    # some output beside the actions is always there for the log
    assert a.q_values is not None or a.action_probs is not None


# ------------------------------------------------------------------- hand-computed
def _constant_head(net, agent: int | None, bias) -> None:
    """Make the last layer of a StackedQNet output ``bias`` whatever the input."""
    with torch.no_grad():
        rows = slice(None) if agent is None else slice(agent, agent + 1)
        net.weights[-1][rows] = 0.0
        net.biases[-1][rows] = torch.tensor(bias, dtype=torch.float32)


def _disc(learner, jb) -> np.ndarray:
    """γ^K per row, K the transition's steps (discount 'step'), or γ ('decision')."""
    dqn = learner.spec.dqn
    k = (jb.t1 - jb.t0) if dqn.discount == "step" else np.ones_like(jb.t0)
    assert dqn.discount != "step" or len(set(k.tolist())) > 1  # several lengths
    return np.array([dqn.gamma ** int(x) for x in k])


@pytest.mark.parametrize("discount", ["decision", "step"])
def test_dqn_td_target_uses_the_target_network_gamma_and_termination(discount):
    learner, _ = filled_learner("dqn", dqn_kw={"discount": discount})
    _constant_head(learner.q_target, None, [1.0, 2.0, 3.0])
    _constant_head(learner.q_net, None, [0.5, 0.25, 0.125])
    pos, t = learner.buffer.draw(learner.rng, 3, 8)
    jb = learner.buffer.sample_rows(pos, t)
    jb.rows.terminated[0] = True  # row 0 (agent 0) does not bootstrap
    loss_N, delta_NB = learner.td_loss(jb, 8)
    scale = learner.spec.dqn.reward_scale
    r = jb.rows.reward.astype(np.float64) * scale
    y = r + _disc(learner, jb) * 3.0 * (~jb.rows.terminated)
    q_sa = np.array([0.5, 0.25, 0.125])[jb.rows.action]
    np.testing.assert_allclose(delta_NB.numpy().ravel(), y - q_sa, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(
        loss_N.detach().numpy(), (0.5 * (y - q_sa) ** 2).reshape(3, 8).mean(1), rtol=1e-5
    )
    assert abs(delta_NB[0, 0].item() - (r[0] - q_sa[0])) < 1e-5  # no γ·3 on row 0


def test_dqn_td_error_reads_q_on_s_and_the_target_on_s_prime():
    """The same δ with networks that do depend on their input (the constant heads above
    cannot tell s from s'): r + γ^K (1 - term) max_a Q'(s', a) - Q(s, a), with θ' ≠ θ."""
    learner, _ = filled_learner("dqn")
    g = torch.Generator().manual_seed(3)
    with torch.no_grad():
        for p in learner.q_target.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.3)
    pos, t = learner.buffer.draw(learner.rng, 3, 8)
    jb = learner.buffer.sample_rows(pos, t)
    _, delta_NB = learner.td_loss(jb, 8)
    with torch.no_grad():
        s = learner.own(learner.states(jb, next_state=False, grad=False)["s"], jb).view(3, 8, -1)
        s2 = learner.own(learner.states(jb, next_state=True, grad=False)["s"], jb).view(3, 8, -1)
        assert not torch.allclose(s, s2)
        q_sa = learner.q_net(s).gather(2, torch.from_numpy(jb.rows.action).view(3, 8, 1))[..., 0]
        boot = learner.q_target(s2).max(dim=2).values
        for wrong in (learner.q_net(s2).max(dim=2).values, learner.q_target(s).max(dim=2).values):
            assert not torch.allclose(wrong, boot)
    r = torch.from_numpy(jb.rows.reward).view(3, 8) * learner.spec.dqn.reward_scale
    keep = torch.from_numpy(_disc(learner, jb) * ~jb.rows.terminated).float().view(3, 8)
    torch.testing.assert_close(delta_NB, r + keep * boot - q_sa, rtol=1e-5, atol=1e-6)



def test_dqn_explores_with_each_pursuers_own_rng():
    """ε = 1: every pursuer's turn is its RNG's uniform draw (after the ε draw), flagged
    as explored; ε = 0 or no RNGs: the greedy turn."""
    learner, env = filled_learner("dqn", episodes=1)
    frame = env.reset(3)
    learner.policy.reset(3)
    greedy = learner.policy.act(frame)
    assert not greedy.explored.any()
    rngs = learner.explore_rngs(1, 0)
    twins = learner.explore_rngs(1, 0)
    explored = learner.policy.act(frame, epsilon=1.0, rngs=rngs)
    assert explored.explored.all()
    want = []
    for r in twins:
        r.random()  # the ε draw
        want.append(int(r.integers(3)))
    np.testing.assert_array_equal(explored.actions, want)
    again = learner.policy.act(frame, epsilon=1.0, rngs=None)
    np.testing.assert_array_equal(again.actions, greedy.actions)


def test_dqn_clips_each_pursuers_gradient_to_its_own_norm(monkeypatch):
    """grad_clip: after a step, pursuer n's gradient over its own slices of the stacked
    parameters has norm min(|g_n|, clip); without a clip it is the loss's gradient."""
    def grads(clip):  # type: ignore[no-untyped-def]
        learner, _ = filled_learner("dqn", dqn_kw={"grad_clip": clip})
        monkeypatch.setattr(learner.opt, "step", lambda: None)
        pos, t = learner.buffer.draw(np.random.default_rng(5), 3, 8)
        learner.gradient_step(learner.buffer.sample_rows(pos, t), 8)
        ps = [p for p in learner.q_net.parameters() if p.grad is not None]
        return torch.sqrt(sum(p.grad.reshape(3, -1).pow(2).sum(1) for p in ps))

    free = grads(None)
    clip = float(free.median())
    clipped = grads(clip)
    assert (free > clip * 1.01).any() and (free < clip * 0.99).any()
    want = torch.minimum(free, torch.tensor(clip))
    torch.testing.assert_close(clipped, want, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("algo", [a for a in ALGOS if a != "ppo"])  # PPO's: below
def test_baseline_update_record_holds_the_update_it_logs(monkeypatch, algo):
    """An off-policy baseline's logged update: its epoch and ε, per-agent first, last and
    mean loss, mean |δ|, actor loss, entropy and any other figure of the steps, as each
    ``gradient_step`` returned them; the ids of the entries its rows came from (each
    agent's own, in the order drawn); draw probabilities by entry length over each
    agent's own entries."""
    learner, _ = filled_learner(algo, updates_per_epoch=3)
    calls = spy(monkeypatch, learner, "gradient_step")
    draws = spy(monkeypatch, learner.buffer, "draw")
    rec = learner.update(2, epsilon=0.25)
    steps = [out for _, out in calls]
    assert rec.epoch == 2 and rec.epsilon == 0.25 and rec.gradient_steps == 3 == len(steps)
    per = learner.draw_size()
    assert [args[1:] for args, _ in calls] == [(per,)] * 3  # rows per pursuer
    fig = {key: np.stack([s[key] for s in steps]) for key in steps[0]}
    loss, td = fig.pop("critic"), fig.pop("td_abs")
    assert not np.allclose(loss[0], loss[-1])  # the steps moved the networks
    np.testing.assert_array_equal(rec.dqn_loss_first, loss[0])
    np.testing.assert_array_equal(rec.dqn_loss_last, loss[-1])
    np.testing.assert_allclose(rec.dqn_loss, loss.mean(0), rtol=1e-6)
    np.testing.assert_allclose(rec.td_abs_mean, td.mean(0), rtol=1e-6)
    assert td.shape == (3, 3) and len(set(td[0].tolist())) == 3  # per agent
    for key, name in (("actor", "actor_loss"), ("entropy", "entropy")):
        want = fig.pop(key).mean(0) if key in fig else np.zeros(3)
        np.testing.assert_allclose(getattr(rec, name), want, rtol=1e-6)
    assert set(rec.extra) == {"td_abs", *fig}
    for key, val in fig.items():  # e.g. TD3-DMAP's q_min_target, T3OMVP's q_tot
        np.testing.assert_allclose(rec.extra[key], val.mean(0), rtol=1e-6)
    ids, agents = learner.buffer.entry_ids(), learner.buffer.entry_agents()
    drawn = np.concatenate([out[0] for _, out in draws], axis=1)  # (N, steps x rows)
    assert drawn.shape == (3, 3 * per)
    np.testing.assert_array_equal(rec.chosen_ids, ids[drawn])
    for n in range(3):
        assert set(rec.chosen_ids[n].tolist()) <= set(ids[agents == n].tolist())
    lengths = learner.buffer.entry_lengths().astype(float)
    own = agents == 0
    np.testing.assert_allclose(rec.probabilities[0, own], lengths[own] / lengths[own].sum())
    assert (rec.probabilities[0, ~own] == 0).all()
    # the fields a baseline has no use for, as the log's readers expect them: no PN
    # (scores NaN, IS weights 1, β 0, no target loss), G's entries as they stand
    g = len(ids)
    assert rec.algo == algo and rec.beta == 0.0
    np.testing.assert_array_equal(rec.entry_ids, ids)
    np.testing.assert_array_equal(rec.entry_agents, agents)
    assert rec.pn_scores.shape == (3, g) and np.isnan(rec.pn_scores).all()
    np.testing.assert_array_equal(rec.is_weights, np.ones((3, g)))
    np.testing.assert_array_equal(rec.target_loss, np.zeros(3, np.float32))
    for name in ("dqn_loss", "dqn_loss_first", "td_abs_mean", "actor_loss", "entropy"):
        assert getattr(rec, name).dtype == np.float32, name


def test_draw_is_uniform_over_each_pursuers_own_transitions():
    learner, _ = filled_learner("dqn")
    pos, t = learner.buffer.draw(np.random.default_rng(0), 3, 4000)
    agents = learner.buffer.entry_agents()
    lengths = learner.buffer.entry_lengths()
    for n in range(3):
        assert (agents[pos[n]] == n).all() and (t[n] < lengths[pos[n]]).all()
        own = np.flatnonzero(agents == n)
        share = np.array([(pos[n] == p).mean() for p in own])
        np.testing.assert_allclose(share, lengths[own] / lengths[own].sum(), atol=0.03)


def test_ppo_gae_by_hand():
    from pepcrl_tools.agents.ppo import gae

    # two experiences: [k0, k1 (terminated)] and [k2 (truncated: bootstraps)]
    r = np.array([1.0, 2.0, 0.5])
    v = np.array([0.5, 1.0, 0.25])
    v_next = np.array([1.0, 9.0, 2.0])  # V(s'_1) = 9 must be ignored: terminated
    term = np.array([False, True, False])
    last = np.array([False, True, True])
    adv, ret = gae(r, v, v_next, term, last, gamma=0.9, lam=0.5)
    d1 = 2.0 - 1.0  # r1 - V(s1), no bootstrap
    d0 = 1.0 + 0.9 * 1.0 - 0.5
    d2 = 0.5 + 0.9 * 2.0 - 0.25
    np.testing.assert_allclose(adv, [d0 + 0.9 * 0.5 * d1, d1, d2], rtol=1e-6)
    np.testing.assert_allclose(ret, adv + v, rtol=1e-6)


def test_ppo_clipped_objective_by_hand():
    from pepcrl_tools.agents.ppo import clipped_policy_loss

    ratio = torch.tensor([1.5, 0.5, 0.5, 1.5, 1.1])
    adv = torch.tensor([1.0, 1.0, -1.0, -1.0, 2.0])
    loss = clipped_policy_loss(torch.log(ratio), torch.zeros(5), adv, 0.2)
    # A>0: the gain is capped at 1+ε; A<0: the loss is never below -A(1-ε); inside: -Aρ
    np.testing.assert_allclose(loss.numpy(), [-1.2, -0.5, 0.8, 1.5, -2.2], rtol=1e-6)


def test_ppo_clears_its_buffer_after_each_update_and_learns_only_fresh_episodes():
    learner, env = filled_learner("ppo")
    assert learner.buffer.full and len(learner.buffer) == 3  # N x episodes_per_epoch
    ids_before = set(learner.buffer.entry_ids().tolist())
    rec = learner.update(1)
    assert len(learner.buffer) == 0 and not learner.buffer.full
    assert set(rec.chosen_ids.ravel().tolist()) == ids_before  # every transition once
    assert rec.gradient_steps == learner.cfg.update_epochs * learner.cfg.minibatches
    assert (rec.entropy > 0).all() and np.isfinite(rec.actor_loss).all()
    assert set(rec.extra) == {"clip_fraction", "approx_kl"}
    # the next epoch's episodes refill G with new entries only
    res = run_episode(env, learner.policy, seed=9, epsilon=1.0, rngs=learner.explore_rngs(1, 0))
    learner.buffer.add_episode(res.arrays)
    assert not set(learner.buffer.entry_ids().tolist()) & ids_before



@pytest.mark.parametrize("discount", ["step", "decision"])
def test_ppo_update_assembles_its_loss_by_hand(monkeypatch, discount):
    """PPO's update with the optimizer held still (every minibatch sees the same
    networks, so ρ = 1): GAE over each entry's transitions in order (its last one marked),
    advantages normalised per minibatch, and per minibatch the loss
    mean(clipped PG) + vf·mean ½(V - R)² - ent·mean H, whose gradient the learner's is;
    the logged figures are each pursuer's row means."""
    import copy

    from pepcrl_tools.agents import ppo as mod

    cfg = mod.Config(update_epochs=2, minibatches=2, ent_coef=0.05, vf_coef=0.7,
                     max_grad_norm=1e9)  # fmt: skip
    learner, _ = filled_learner("ppo", algo_cfg=cfg, dqn_kw={"discount": discount})
    assert learner.spec.dqn.discount == discount
    monkeypatch.setattr(learner.opt, "step", lambda: None)
    monkeypatch.setattr(learner.feature_opt, "step", lambda: None)
    buf = learner.buffer
    lengths = buf.entry_lengths()
    pos = np.concatenate([np.full(n, i) for i, n in enumerate(lengths)])
    k = np.concatenate([np.arange(n) for n in lengths])
    last = np.concatenate([np.arange(n) == n - 1 for n in lengths])
    jb = buf.sample_rows(pos, k)
    rng = copy.deepcopy(learner.rng)
    params = [*learner.actor.parameters(), *learner.critic.parameters()]
    with torch.no_grad():
        s = learner.own(learner.states(jb, next_state=False, grad=False)["s"], jb)
        s2 = learner.own(learner.states(jb, next_state=True, grad=False)["s"], jb)
        v2 = learner.critic(s2[None])[0, :, 0].numpy()
        v0 = learner.critic(s[None])[0, :, 0].numpy()
    r = jb.rows.reward.astype(np.float64) * learner.spec.dqn.reward_scale
    gam = _disc(learner, jb)
    adv_all = np.zeros(len(r))
    run = 0.0
    for i in range(len(r) - 1, -1, -1):  # GAE, written out
        keep = 0.0 if jb.rows.terminated[i] else 1.0
        run = 0.0 if last[i] else run
        run = r[i] + gam[i] * keep * v2[i] - v0[i] + gam[i] * 0.95 * keep * run
        adv_all[i] = run
    ret_all = adv_all + v0
    sums = {key: np.zeros(3) for key in ("critic", "actor", "entropy")}
    counts = np.zeros(3)
    act = torch.from_numpy(jb.rows.action)
    for _ in range(2):
        for mb in np.array_split(rng.permutation(len(pos)), 2):
            logits = learner.actor(s[mb][None])[0]
            value = learner.critic(s[mb][None])[0, :, 0]
            logp_all = torch.log_softmax(logits, 1)
            ent = -(logp_all.exp() * logp_all).sum(1)
            adv = torch.from_numpy(adv_all[mb]).float()
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            logp = logp_all.gather(1, act[mb][:, None])[:, 0]
            pg = -adv * torch.exp(logp - logp.detach())  # ρ = 1, with ρ's gradient ∇logp
            v_loss = 0.5 * (value - torch.from_numpy(ret_all[mb]).float()).pow(2)
            loss = pg.mean() + 0.7 * v_loss.mean() - 0.05 * ent.mean()
            for key, val in (("critic", v_loss), ("actor", pg), ("entropy", ent)):
                np.add.at(sums[key], jb.rows.agent[mb], val.detach().numpy())
            np.add.at(counts, jb.rows.agent[mb], 1.0)
    want_grads = torch.autograd.grad(loss, params, allow_unused=True)
    rec = learner.update(1)
    close = dict(rtol=1e-4, atol=1e-5)
    for prm, want in zip(params, want_grads, strict=True):
        if want is not None:
            torch.testing.assert_close(prm.grad, want, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(rec.dqn_loss, sums["critic"] / counts, **close)
    np.testing.assert_allclose(rec.actor_loss, sums["actor"] / counts, **close)
    np.testing.assert_allclose(rec.entropy, sums["entropy"] / counts, **close)
    np.testing.assert_allclose(rec.extra["clip_fraction"], 0.0)
    np.testing.assert_allclose(rec.extra["approx_kl"], 0.0, atol=1e-6)
    assert rec.gradient_steps == 4 and np.abs(sums["actor"]).max() > 1e-3


def _linear_in_action(net, s_dim: int, v, c: float, agents=slice(None)) -> None:
    """Make a 3-layer StackedQNet critic Q(s, a) = c + v·a exactly, for a one-hot or
    probability vector a appended to s (weights on the action inputs only, ReLU-safe
    for v >= 0)."""
    with torch.no_grad():
        for w, b in zip(net.weights, net.biases, strict=True):
            w[agents] = 0.0
            b[agents] = 0.0
        net.weights[0][agents, s_dim : s_dim + 3, 0] = torch.tensor(v, dtype=torch.float32)
        net.weights[1][agents, 0, 0] = 1.0
        net.weights[2][agents, 0, 0] = 1.0
        net.biases[2][agents] = c


def test_ddpg_critic_target_uses_the_target_actors_argmax_and_the_target_critic():
    learner, _ = filled_learner("ddpg")
    s_dim = learner.s_dim
    _linear_in_action(learner.critic_target, s_dim, [1.0, 4.0, 2.0], c=0.5)
    _linear_in_action(learner.critic, s_dim, [9.0, 9.0, 9.0], c=9.0)  # must not be used
    _constant_head(learner.actor_target, None, [0.0, 0.0, 3.0])  # μ' picks turn 2
    _constant_head(learner.actor, None, [5.0, 0.0, 0.0])  # μ would pick 0: not used
    pos, t = learner.buffer.draw(learner.rng, 3, 8)
    jb = learner.buffer.sample_rows(pos, t)
    jb.rows.terminated[3] = True
    y = learner.td_target(jb, 8).numpy().ravel()
    r = jb.rows.reward.astype(np.float64) * learner.spec.dqn.reward_scale
    expected = r + _disc(learner, jb) * (0.5 + 2.0) * (~jb.rows.terminated)
    np.testing.assert_allclose(y, expected, rtol=1e-5, atol=1e-6)
    assert learner.spec.dqn.lr == 1e-3 and learner.spec.dqn.tau == 0.01



def _held_still_actor_critic(algo: str, cfg, monkeypatch):  # type: ignore[no-untyped-def]
    """A filled actor-critic learner whose target networks differ from the online ones
    and whose optimizer steps only record (loss, keyword arguments): nothing moves."""
    learner, _ = filled_learner(algo, algo_cfg=cfg)
    g = torch.Generator().manual_seed(9)
    with torch.no_grad():
        for net in (learner.critic_target, learner.actor_target):
            for prm in net.parameters():
                prm.add_(torch.randn(prm.shape, generator=g) * 0.3)
    steps: list[tuple[float, dict]] = []
    monkeypatch.setattr(learner, "step_", lambda loss, params, opt, **kw: steps.append(
        (float(loss.detach()), kw)))
    return learner, steps

@pytest.mark.parametrize("algo", ["ddpg", "maddpg"])
def test_actor_critic_losses_by_hand(algo, monkeypatch):
    """One DDPG / MADDPG step with the networks held still: the critic's loss is
    mean ½(y - Q(x, a))² with y = r + γ^K (1 - term) Q'(x', μ'(s')) (MADDPG: the joint
    next turns of every target actor, on the global state), the actor's is
    -Q(x, sample) + logit_l2 · mean logit² (MADDPG: only the row's own turn replaced by
    its sample), and the critic's step trains the feature net, the actor's does not."""
    import importlib

    mod = importlib.import_module(f"pepcrl_tools.agents.{algo}")
    learner, steps = _held_still_actor_critic(algo, mod.Config(logit_l2=0.5), monkeypatch)
    gumbel = spy(monkeypatch, mod, "hard_gumbel_softmax")
    monkeypatch.setattr(mod, "soft_update_", lambda *a: None)
    n, bsz = 3, 8
    pos, t = learner.buffer.draw(learner.rng, n, bsz)
    jb = learner.buffer.sample_rows(pos, t)
    out = learner.gradient_step(jb, bsz)
    one_hot = mod.one_hot if algo == "ddpg" else importlib.import_module(
        "pepcrl_tools.agents.ddpg").one_hot
    r = torch.from_numpy(jb.rows.reward).view(n, bsz) * learner.spec.dqn.reward_scale
    keep = torch.from_numpy(_disc(learner, jb) * ~jb.rows.terminated).float().view(n, bsz)
    with torch.no_grad():
        now = learner.states(jb, next_state=False, grad=False)
        nxt = learner.states(jb, next_state=True, grad=False)
        if algo == "ddpg":
            s = learner.own(now["s"], jb).view(n, bsz, -1)
            s2 = learner.own(nxt["s"], jb).view(n, bsz, -1)
            a2 = one_hot(learner.actor_target(s2).argmax(2))
            y = r + keep * learner.critic_target(torch.cat([s2, a2], 2))[..., 0]
            a = one_hot(torch.from_numpy(jb.rows.action).view(n, bsz))
            q = learner.critic(torch.cat([s, a], 2))[..., 0]
            logits = learner.actor(s)
            q_pi = learner.critic(torch.cat([s, gumbel[0][1].detach()], 2))[..., 0]
            l2 = logits.pow(2).mean(dim=(1, 2))
            actor = -q_pi.mean(1) + 0.5 * l2
            p = torch.softmax(logits, 2)
            entropy = -(p * torch.log(p + 1e-12)).sum(2).mean(1)
        else:
            b = nxt["s"].shape[0]
            a2 = one_hot(learner.actor_target(nxt["s"].reshape(1, b * n, -1))[0].argmax(1))
            x2 = mod.critic_input(nxt["g"], a2.view(b, n, 3))
            y = r + keep * learner.critic_target(x2.view(n, bsz, -1))[..., 0]
            joint = one_hot(torch.from_numpy(jb.joint_action))
            q = learner.critic(mod.critic_input(now["g"], joint).view(n, bsz, -1))[..., 0]
            own = learner.own(now["s"], jb)
            logits = learner.actor(own[None])[0]
            rows = torch.arange(b)
            joint[rows, torch.from_numpy(jb.rows.agent)] = gumbel[0][1].detach()
            q_pi = learner.critic(mod.critic_input(now["g"], joint).view(n, bsz, -1))[..., 0]
            actor = (-q_pi + 0.5 * logits.pow(2).mean(1).view(n, bsz)).mean(1)
            p = torch.softmax(logits, 1)
            entropy = -(p * torch.log(p + 1e-12)).sum(1).view(n, bsz).mean(1)
    critic = (0.5 * (y - q).pow(2)).mean(1)
    assert (critic > 0).all() and not torch.allclose(q_pi, q)
    close = dict(rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out["critic"], critic.numpy(), **close)
    np.testing.assert_allclose(out["td_abs"], (y - q).abs().mean(1).numpy(), **close)
    np.testing.assert_allclose(out["actor"], actor.numpy(), **close)
    np.testing.assert_allclose(out["entropy"], entropy.numpy(), **close)
    (critic_loss, critic_kw), (actor_loss, actor_kw) = steps
    assert critic_loss == pytest.approx(float(critic.sum()), rel=1e-5)
    per = 1 if algo == "ddpg" else n  # MADDPG's actor loss: the mean over the pursuers
    assert actor_loss == pytest.approx(float(actor.sum()) / per, rel=1e-5)
    assert critic_kw == {"features": True, "stacked": n}
    # DDPG's actors are N stacked networks, clipped each on its own; MADDPG's is shared
    assert actor_kw["features"] is False and actor_kw.get("stacked", 1) == n // per


def test_hard_gumbel_softmax_is_one_hot_with_the_soft_gradient():
    from pepcrl_tools.agents.baseline import hard_gumbel_softmax

    logits = torch.tensor([[0.0, 1.0, -1.0], [2.0, 0.0, 0.0]], requires_grad=True)
    y = hard_gumbel_softmax(logits, torch.Generator().manual_seed(0))
    assert ((y == 0) | (y == 1)).all() and (y.sum(1) == 1).all()
    (y * torch.tensor([1.0, 2.0, 3.0])).sum().backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0  # straight-through


def test_maddpg_centralised_critic_input_is_the_global_state_and_joint_turns():
    learner, _ = filled_learner("maddpg")
    pos, t = learner.buffer.draw(learner.rng, 3, 4)
    jb = learner.buffer.sample_rows(pos, t)
    x, _ = learner.critic_inputs(jb, grad=False)
    r = jb.rows
    f = learner.features(r.bv, grad=False).numpy()
    d = learner.map.loc_dim
    assert x.shape == (12, 1 + 3 * d + 2 * d + 2 + f.shape[1] + 3 * 3)
    for i in range(12):
        onehots = np.zeros((3, 3), np.float32)
        onehots[np.arange(3), jb.joint_action[i]] = 1.0
        parts = [[jb.t0[i] / 800.0], r.loc_p[i].ravel(), r.loc_e[i].ravel()]
        want = np.concatenate([*parts, r.captured[i].astype(np.float32), f[i], onehots.ravel()])
        np.testing.assert_allclose(x[i].numpy(), want, rtol=1e-6)
        # the row's own turn is the one its transition took, on its first frame
        assert jb.joint_action[i, r.agent[i]] == r.action[i]
    # and the joint turns come from the other pursuers' logged actions at that frame
    ep = learner.buffer._episodes[int(jb.episode[0])]
    np.testing.assert_array_equal(jb.joint_action[0], ep.actions[jb.t0[0]])


def test_td3_target_takes_the_smaller_twin_and_the_smoothed_target_policy():
    learner, _ = filled_learner("td3-dmap")
    s_dim = learner.s_dim
    # Q1'(s', p) = 1 + 2·p, Q2'(s', p) = 0.5 + 1·p (per entry): Q2' is the smaller
    _linear_in_action(learner.critic_target, s_dim, [2.0, 2.0, 2.0], c=1.0, agents=slice(0, 1))
    _linear_in_action(learner.critic_target, s_dim, [1.0, 1.0, 1.0], c=0.5, agents=slice(1, 2))
    pos, t = learner.buffer.draw(learner.rng, 3, 8)
    jb = learner.buffer.sample_rows(pos, t)
    y = learner.td_target(jb).numpy()
    # p̃ sums to 1 whatever the noise, so min(Q1', Q2') = min(1 + 2, 0.5 + 1) = 1.5
    team = jb.joint_reward.astype(np.float64).mean(1)
    r = (jb.rows.reward + 0.5 * team) * learner.spec.dqn.reward_scale
    want = r + _disc(learner, jb) * 1.5 * (~jb.rows.terminated)
    np.testing.assert_allclose(y, want, rtol=1e-5, atol=1e-6)
    from pepcrl_tools.agents.td3_dmap import clipped_double_q, smoothed_probs

    assert clipped_double_q(torch.tensor([3.0, -1.0]), torch.tensor([2.0, 0.0])).tolist() == [
        2.0,
        -1.0,
    ]
    p = smoothed_probs(torch.tensor([[1.0, 0.0, 0.0]]), 10.0, 0.5, torch.Generator())
    assert torch.allclose(p.sum(1), torch.ones(1)) and (p > 0).all()
    assert (p[0] - torch.tensor([1.0, 0.0, 0.0])).abs().max() <= 1.0  # noise clipped



def test_td3_step_by_hand_and_the_exact_smoothing_noise(monkeypatch):
    """One TD3-DMAP step, networks held still and θ' ≠ θ: y = own + w·team reward (scaled)
    + γ^K (1 - term) min(Q1', Q2')(s', p̃') with p̃' the smoothed target policy; the
    critic's loss is mean ½[(y - Q1)² + (y - Q2)²], the actor's -Q1(s, μ(s)) + λ·mean
    logit² (λ = logit_l2, 1e-3 by default; policy delay 1: every step), and
    p̃ = normalise(clamp(p + clamp(σ·N(0, 1), -c, c), 1e-6, 1)) with the generator's own
    draws."""
    from pepcrl_tools.agents import td3_dmap as mod

    learner, steps = _held_still_actor_critic("td3-dmap", mod.Config(policy_delay=1), monkeypatch)
    monkeypatch.setattr(mod, "soft_update_", lambda *a: None)
    real_smooth = mod.smoothed_probs
    smoothed = spy(monkeypatch, mod, "smoothed_probs")
    pos, t = learner.buffer.draw(learner.rng, 3, 8)
    jb = learner.buffer.sample_rows(pos, t)
    out = learner.gradient_step(jb, 8)
    ((p2_in, *_), p2), = smoothed
    cat = torch.cat
    with torch.no_grad():
        s = learner.own(learner.states(jb, next_state=False, grad=False)["s"], jb)
        s2 = learner.own(learner.states(jb, next_state=True, grad=False)["s"], jb)
        torch.testing.assert_close(p2_in, torch.softmax(learner.actor_target(s2[None])[0], 1))
        q2 = learner.critic_target(cat([s2, p2], 1)[None].expand(2, -1, -1))[..., 0]
        assert not torch.allclose(q2[0], q2[1])
        team = torch.from_numpy(jb.joint_reward).mean(1)
        r = (torch.from_numpy(jb.rows.reward) + 0.5 * team) * learner.spec.dqn.reward_scale
        keep = torch.from_numpy(_disc(learner, jb) * ~jb.rows.terminated).float()
        y = r + keep * torch.minimum(q2[0], q2[1])
        a = torch.nn.functional.one_hot(torch.from_numpy(jb.rows.action), 3).float()
        q = learner.critic(cat([s, a], 1)[None].expand(2, -1, -1))[..., 0]
        logits = learner.actor(s[None])[0]
        p = torch.softmax(logits, 1)
        actor = -learner.critic(cat([s, p], 1)[None].expand(2, -1, -1))[0, :, 0]
        actor = actor + learner.cfg.logit_l2 * logits.pow(2).mean(1)  # (1e-3 by default)
        entropy = -(p * torch.log(p + 1e-12)).sum(1)
    critic = 0.5 * ((y - q[0]).pow(2) + (y - q[1]).pow(2))

    def per(x):  # type: ignore[no-untyped-def]
        return x.view(3, -1).mean(1).numpy()

    close = dict(rtol=1e-5, atol=1e-6)
    for key, want in (("q_min_target", y), ("critic", critic), ("actor", actor),
                      ("entropy", entropy), ("td_abs", (y - q[0]).abs())):  # fmt: skip
        np.testing.assert_allclose(out[key], per(want), **close, err_msg=key)
    (c_loss, c_kw), (a_loss, a_kw) = steps
    assert c_loss == pytest.approx(float(critic.mean()), rel=1e-5) and c_kw == {"features": True}
    assert a_loss == pytest.approx(float(actor.mean()), rel=1e-5) and a_kw == {"features": False}
    assert learner.grad_steps == 1
    # the smoothing, draw for draw
    probs = torch.tensor([[0.7, 0.2, 0.1], [0.0, 0.5, 0.5]])
    noise = (torch.randn(probs.shape, generator=torch.Generator().manual_seed(5)) * 0.4)
    want = (probs + noise.clamp(-0.3, 0.3)).clamp(1e-6, 1.0)
    got = real_smooth(probs, 0.4, 0.3, torch.Generator().manual_seed(5))
    assert (noise.abs() > 0.3).any() and (noise.abs() < 0.3).any()  # both sides of the clip
    torch.testing.assert_close(got, want / want.sum(1, keepdim=True))


def test_td3_logit_l2_adds_the_mean_squared_logit_to_the_actor_loss(monkeypatch):
    """algo.logit_l2 = λ: the actor's loss per row is -Q1(s, μ(s)) + λ·mean logit², the
    critic's loss is untouched (the same step with λ = 0 gives the difference)."""
    from pepcrl_tools.agents import td3_dmap as mod
    from pepcrl_tools.sim.config import ConfigError

    losses = {}
    for lam in (0.0, 0.25):
        learner, steps = _held_still_actor_critic(
            "td3-dmap", mod.Config(policy_delay=1, logit_l2=lam), monkeypatch
        )
        monkeypatch.setattr(mod, "soft_update_", lambda *a: None)
        pos, t = learner.buffer.draw(learner.rng, 3, 8)
        jb = learner.buffer.sample_rows(pos, t)
        learner.gradient_step(jb, 8)
        with torch.no_grad():
            s = learner.own(learner.states(jb, next_state=False, grad=False)["s"], jb)
            l2 = float(learner.actor(s[None])[0].pow(2).mean())
        (c_loss, _), (a_loss, _) = steps
        losses[lam] = (c_loss, a_loss, l2)
    (c0, a0, l2_0), (c1, a1, l2_1) = losses[0.0], losses[0.25]
    assert l2_0 == pytest.approx(l2_1) and l2_1 > 1e-4  # (the same networks and batch)
    assert c1 == pytest.approx(c0, rel=1e-6)
    assert a1 - a0 == pytest.approx(0.25 * l2_1, rel=1e-4)
    with pytest.raises(ConfigError, match="logit_l2"):
        mod.Config(logit_l2=-1.0)


def _changed(before, params) -> bool:
    return any(not torch.equal(a, b) for a, b in zip(before, params, strict=True))


def test_td3_actor_and_targets_move_only_every_second_critic_step():
    learner, _ = filled_learner("td3-dmap")
    assert learner.cfg.policy_delay == 2
    changed = []
    for _ in range(4):
        nets = (learner.actor, learner.critic_target, learner.critic)
        before = [[p.detach().clone() for p in net.parameters()] for net in nets]
        pos, t = learner.buffer.draw(learner.rng, 3, 8)
        learner.gradient_step(learner.buffer.sample_rows(pos, t), 8)
        moved, moved_t, moved_c = (
            _changed(b, n.parameters()) for b, n in zip(before, nets, strict=True)
        )
        assert moved_c and moved == moved_t
        changed.append(moved)
    assert changed == [False, True, False, True]


def test_td3_curriculum_falls_from_20_m_to_d_min():
    learner, _ = filled_learner("td3-dmap", epochs=10)
    d = [learner.capture_distance(e, 5.0) for e in range(10)]
    assert d[0] == 20.0 and d[5] == 5.0 and d[9] == 5.0 and d[2] == pytest.approx(20 - 15 * 0.4)
    assert all(a >= b for a, b in zip(d, d[1:], strict=False))


def test_t3omvp_team_merges_an_observation_constrained_view_on_a_small_map():
    from pepcrl_tools.agents.t3omvp import entity_frames, lane_of, reach_matrix, team_view

    # a one-way chain of 6 lanes: 0 -> 1 -> 2 -> 3 -> 4 -> 5
    rt = np.zeros((6, 6), np.float32)
    for i in range(5):
        rt[i, i + 1] = 1.0
    reach = reach_matrix(rt, hops=1)
    assert reach[2].tolist() == [False, True, True, True, False, False]  # behind, own, ahead
    lane_p = np.array([0, 4])
    lane_e = np.array([1, 3, 5, 2])
    captured = np.array([False, False, False, True])
    seen, merged = team_view(reach, lane_p, lane_e, captured)
    # pursuer 0 (lane 0) sees the evader on lane 1; pursuer 1 (lane 4) those on 3 and 5;
    # the captured one on lane 2 is nobody's; the team sees the union
    assert seen.tolist() == [[True, False, False, False], [False, True, True, False]]
    assert merged.tolist() == [True, True, True, False]
    seen2, merged2 = team_view(reach, np.array([0, 0]), lane_e, np.zeros(4, bool))
    assert merged2.tolist() == [True, False, False, False]  # both at lane 0: only lane 1
    enc = MapEncoding.from_arrays(rt, np.full(6, 100.0, np.float32))
    loc_e = enc.loc(lane_e, np.full(4, 50.0))
    assert lane_of(loc_e, enc.codes.shape[1]).tolist() == lane_e.tolist()
    p, e = entity_frames(enc.loc(np.array([0, 0]), np.zeros(2)), loc_e, merged2, np.zeros(4, bool))
    np.testing.assert_array_equal(e[1:], 0.0)  # unseen evaders carry nothing
    np.testing.assert_array_equal(e[0, :-2], loc_e[0])
    assert e[0, -2] == 1.0 and (p[:, -2] == 1.0).all()


def test_t3omvp_tokens_by_hand_and_the_frozen_agent_equals_the_module():
    from pepcrl_tools.agents.t3omvp import Config, FrozenAgent, TransformerAgent

    # one frame, 3 pursuers and 2 evaders, a history of 1 and 2 features per entity
    p = np.array([[[[1, 2], [3, 4], [5, 6]]]], np.float32)  # (B, H, N, x)
    e = np.array([[[[7, 8], [9, 10]]]], np.float32)
    route = np.array([[[0.1, 0.2, 0.3], [0.4, 0.5, 0.6], [0.7, 0.8, 0.9]]], np.float32)
    table0, index0 = token_table_of(p, e, route)  # targets 1, none, 0; t 400 of 800
    tok = table0[0][index0[0]]
    assert tok.shape == (3, 5, 2 + 3 + 1 + 1 + 3)
    # pursuer 1's sequence: itself, teammates 0 and 2, evaders 0 and 1 (no target)
    np.testing.assert_array_equal(tok[1, :, :2], [[3, 4], [1, 2], [5, 6], [7, 8], [9, 10]])
    np.testing.assert_array_equal(tok[1, :, 2:5], [[1, 0, 0], [0, 1, 0], [0, 1, 0],
                                                   [0, 0, 1], [0, 0, 1]])  # fmt: skip
    np.testing.assert_array_equal(tok[:, :, 5], [[0, 0, 0, 0, 1], [0] * 5, [0, 0, 0, 1, 0]])
    np.testing.assert_array_equal(tok[..., 6], 0.5)  # t / time_scale
    np.testing.assert_array_equal(tok[:, 0, 7:], route[0])  # the self token's route
    np.testing.assert_array_equal(tok[:, 1:, 7:], 0.0)
    # the per-step decisions' frozen tensors give the module's Q-values, batched
    # (decide, over the token table) and one sequence at a time
    learner, env = filled_learner("t3omvp", episodes=1)
    learner.update(1)  # weights away from their initial draw
    policy = learner.policy
    frame = env.reset(3)
    policy.reset(3)
    for _ in range(6):
        frame = env.step(np.array([0, 1, 2]), np.zeros(3, np.int64))
        obs = policy.observe(frame)
    table, index = policy.table(obs)
    tok_t = torch.from_numpy(table[0][index])
    f = torch.from_numpy(obs.feature)
    net = FrozenAgent(learner.agent)
    with torch.no_grad():
        want = learner.agent(tok_t, f[None])[0]
    got = net.decide(torch.from_numpy(table[0]), torch.from_numpy(index[0]), f)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(net(tok_t[:, 1:2], f[None])[0, 0], want[1], rtol=1e-5, atol=1e-5)
    assert want.std(0).max() > 1e-3  # the pursuers' Q-values differ
    cfg = Config(embed=8, heads=2, blocks=1)  # one block: the first is also the last
    small = TransformerAgent(token_dim=tok.shape[-1], feature_dim=4, cfg=cfg,
                             generator=torch.Generator().manual_seed(5))  # fmt: skip
    tok3, f4 = torch.from_numpy(tok), torch.arange(4.0)
    with torch.no_grad():
        want3 = small(tok3[None], f4[None])[0]
    table3, index3 = (torch.from_numpy(a[0]) for a in token_table_of(p, e, route))
    torch.testing.assert_close(FrozenAgent(small).decide(table3, index3, f4), want3)


@pytest.mark.parametrize("n", [1, 2, 5, 8])
def test_t3omvp_token_index_is_self_then_teammates_in_order_then_evaders(n):
    from pepcrl_tools.agents.t3omvp import token_table

    m = 3
    p = np.arange(2 * n * 4, dtype=np.float32).reshape(1, 2, n, 4)
    e = -np.arange(2 * m * 4, dtype=np.float32).reshape(1, 2, m, 4)
    targets = np.array([[i % (m + 1) - 1 for i in range(n)]])  # -1: no target
    table, index = token_table(p, e, targets, np.array([8]), 16.0)
    for i in range(n):
        want = [i] + [n + j for j in range(n) if j != i]
        want += [2 * n + j + (m if targets[0, i] == j else 0) for j in range(m)]
        assert index[0, i].tolist() == want
    np.testing.assert_array_equal(table[0, :n, :8], table[0, n : 2 * n, :8])
    np.testing.assert_array_equal(table[0, :, 8:11].argmax(1), [0] * n + [1] * n + [2] * 2 * m)
    np.testing.assert_array_equal(table[0, :, 11], [0] * (2 * n + m) + [1] * m)
    np.testing.assert_array_equal(table[0, :, 12], 0.5)


@pytest.mark.parametrize("blocks", [1, 2, 3])
def test_t3omvp_batched_decision_is_bit_for_bit_the_sequence_wise_one(blocks):
    from pepcrl_tools.agents.t3omvp import Config, FrozenAgent, TransformerAgent

    # T3OMVP's width and heads (and 1 or 3 blocks: the first block is also the last, or
    # one runs between them), weights away from their initial draw; N = 8, M = 5
    gen = torch.Generator().manual_seed(blocks)
    agent = TransformerAgent(token_dim=55, feature_dim=32, cfg=Config(blocks=blocks),
                             generator=gen)  # fmt: skip
    with torch.no_grad():
        for p in agent.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=gen))
    net = FrozenAgent(agent)
    got = []
    for _ in range(3):  # the same workspaces again, on another frame
        table, f = torch.randn(26, 55, generator=gen), torch.randn(32, generator=gen)
        index = torch.randint(0, 26, (8, 13), generator=gen)
        want = net.table_q(table[None], index[None], f[None])[0]
        q = net.decide(table, index, f)
        assert torch.equal(q, want)  # bit for bit, not just close
        got.append((q, q.clone()))
    for q, kept in got:  # no call overwrote an earlier call's Q-values
        assert torch.equal(q, kept)
    with torch.no_grad():
        module = agent(table[index][None], f[None])[0]
    torch.testing.assert_close(q, module, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("blocks", [1, 2, 3])
def test_t3omvp_training_forward_on_token_tables_is_the_module_with_its_gradients(blocks):
    """The learner's agents run AgentMath.table_q over a batch of frames' token tables,
    live (through the module's own parameters) for the online agent: the module's
    Q-values on the gathered sequences, and the module's gradient of any loss of them,
    to float rounding; and the product work it saves is the point (fewer multiply-adds
    than the module's, measured by the shapes it runs)."""
    from pepcrl_tools.agents.t3omvp import AgentMath, Config, TransformerAgent

    gen = torch.Generator().manual_seed(10 + blocks)
    agent = TransformerAgent(token_dim=55, feature_dim=32, cfg=Config(blocks=blocks),
                             generator=gen)  # fmt: skip
    with torch.no_grad():
        for p in agent.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=gen))
    b, n, t, k = 7, 8, 13, 26  # 7 frames, N = 8, M = 5
    table, f = torch.randn(b, k, 55, generator=gen), torch.randn(b, 32, generator=gen)
    index = torch.randint(0, k, (b, n, t), generator=gen)
    pick = torch.randint(0, 3, (b, n, 1), generator=gen)
    weight = torch.randn(b, n, generator=gen)

    def loss_and_grads(q):
        loss = (weight * q.gather(2, pick)[..., 0]).pow(2).sum()
        return q.detach(), torch.autograd.grad(loss, list(agent.parameters()), allow_unused=True)

    want_q, want_g = loss_and_grads(agent(gathered(table, index), f))
    got_q, got_g = loss_and_grads(AgentMath(agent, live=True).table_q(table, index, f))
    torch.testing.assert_close(got_q, want_q, rtol=1e-5, atol=1e-5)
    assert want_q.std(1).max() > 1e-3  # the pursuers' Q-values differ
    for name_g, w, g in zip([nm for nm, _ in agent.named_parameters()], want_g, got_g,
                            strict=True):  # fmt: skip
        if w is None or not w.abs().max() > 0:
            assert g is None or not g.abs().max() > 0, name_g
            continue
        torch.testing.assert_close(g, w, rtol=1e-4, atol=1e-5, msg=name_g)
    # detached, the same values, and no graph
    with torch.no_grad():
        frozen = AgentMath(agent).table_q(table, index, f)
    torch.testing.assert_close(frozen, want_q, rtol=1e-5, atol=1e-5)
    assert not AgentMath(agent).table_q(table, index, f).requires_grad


def gathered(table, index):
    """(B, N, T, X) tokens: ``table[b, index[b]]``, from a learner's batch_table."""
    return table[torch.arange(table.shape[0])[:, None, None], index]


def token_table_of(p, e, route):
    from pepcrl_tools.agents.t3omvp import token_table

    return token_table(p, e, np.array([[1, -1, 0]]), np.array([400]), 800.0, route)


def test_qmix_weights_are_never_negative_and_q_tot_is_monotonic():
    from pepcrl_tools.agents.t3omvp import Config, QMixer

    mixer = QMixer(n_agents=3, state_dim=5, cfg=Config(hyper_hidden=8, mix_embed=4),
                   generator=torch.Generator().manual_seed(1))  # fmt: skip
    g = torch.randn(64, 5, generator=torch.Generator().manual_seed(2)) * 3
    w1, w2 = mixer.weights(g)
    assert (w1 >= 0).all() and (w2 >= 0).all() and (w1 > 0).any()
    q = torch.randn(64, 3, generator=torch.Generator().manual_seed(3), requires_grad=True)
    mixer(q, g).sum().backward()
    assert q.grad is not None and (q.grad >= 0).all()
    with torch.no_grad():
        base = mixer(q, g)
        for i in range(3):
            up = q.clone()
            up[:, i] += 1.0
            assert (mixer(up, g) >= base - 1e-6).all()
    # by hand: hypernets that output constants. W1 = |[-1, 2, 0.5]|, b1 = 0.25, W2 = |-2|, V = 1
    hand = QMixer(n_agents=3, state_dim=2, cfg=Config(hyper_hidden=2, mix_embed=1),
                  generator=torch.Generator().manual_seed(0))  # fmt: skip
    with torch.no_grad():
        for p in hand.parameters():
            p.zero_()
        hand.hyper_w1[2].bias.copy_(torch.tensor([-1.0, 2.0, 0.5]))
        hand.hyper_b1.bias.fill_(0.25)
        hand.hyper_w2[2].bias.fill_(-2.0)
        hand.value[2].bias.fill_(1.0)
        out = hand(torch.tensor([[1.0, -2.0, 4.0], [1.0, 1.0, 1.0]]), torch.zeros(2, 2))
    h = np.array([1 * 1 - 2 * 2 + 0.5 * 4 + 0.25, 1 + 2 + 0.5 + 0.25])
    h = np.where(h > 0, h, np.expm1(h))  # elu
    np.testing.assert_allclose(out.numpy(), 2.0 * h + 1.0, rtol=1e-6)


@pytest.mark.parametrize("algo", only_in_default("ppo"))  # PPO: G is cleared between epochs
def test_resume_from_a_saved_state_continues_as_the_uninterrupted_run(algo, tmp_path):
    import io

    env = CountingFakeWorld(max_steps=14)
    spec = small_spec(algo, env, episodes_per_epoch=2, checkpoint_every=1)
    saved: dict[int, bytes] = {}

    def keep(state) -> None:  # what `record` writes to RUN/resume/epoch_K.pt
        buf = io.BytesIO()
        torch.save(state, buf)
        saved[state.epoch] = buf.getvalue()

    def run(out, resume=None):
        return train(
            lambda: CountingFakeWorld(max_steps=14), train_cfg=spec.train, dqn_cfg=spec.dqn,
            pn_cfg=spec.pn, cognition_cfg=spec.cognition, algo_cfg=spec.algo_cfg,
            checkpoint_dir=out, on_epoch_end=keep, resume=resume,
        )  # fmt: skip

    full = run(tmp_path / "full")
    state = torch.load(io.BytesIO(saved[1]), weights_only=False)
    resumed = run(tmp_path / "resumed", resume=state)
    want = [e.sha256 for e in full.checkpoints[-1][1]]
    assert [e.sha256 for e in resumed.checkpoints[-1][1]] == want


@pytest.mark.parametrize("algo", only_in_default("t3omvp"))  # T3OMVP: its frame history
def test_policy_builder_rebuilds_the_same_policy_after_pickling(algo):
    import pickle

    learner, env = filled_learner(algo)
    learner.update(1)
    policy = pickle.loads(pickle.dumps(learner.policy_builder()))()
    frame = env.reset(4)
    learner.policy.reset(4)
    policy.reset(4)
    for _ in range(3):
        a, b = learner.policy.act(frame), policy.act(frame)
        np.testing.assert_array_equal(a.actions, b.actions)
        for key in ("q_values", "action_probs", "values"):
            if getattr(a, key) is not None:
                np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        frame = env.step(a.actions, a.targets)


def test_joint_rewards_and_gae_discount_per_step_inside_a_transition():
    """discount 'step': a K-step transition's rewards are Σ γ^k r_k for every pursuer,
    and GAE takes γ^K per transition."""
    from pepcrl_tools.agents.ppo import gae

    learner, _ = filled_learner("td3-dmap", dqn_kw={"discount": "step"})
    gamma = learner.spec.dqn.gamma
    pos, t = learner.buffer.draw(learner.rng, 3, 6)
    jb = learner.buffer.sample_rows(pos, t)
    for i in range(len(jb.t0)):
        ep = learner.buffer._episodes[int(jb.episode[i])]
        seg = ep.rewards[jb.t0[i] : jb.t1[i]].astype(np.float64)
        want = (gamma ** np.arange(len(seg))[:, None] * seg).sum(0)
        np.testing.assert_allclose(jb.joint_reward[i], want, rtol=1e-5, atol=1e-4)
        own = jb.rows.agent[i]
        assert jb.rows.reward[i] == pytest.approx(float(want[own]), rel=1e-5, abs=1e-4)
    r = np.array([1.0, 2.0])
    v, v_next = np.array([0.5, 1.0]), np.array([1.0, 3.0])
    g = np.array([0.5, 0.25])  # γ^K of each transition
    adv, _ = gae(r, v, v_next, np.array([False, False]), np.array([False, True]), g, 0.5)
    d1 = 2.0 + 0.25 * 3.0 - 1.0
    d0 = 1.0 + 0.5 * 1.0 - 0.5
    np.testing.assert_allclose(adv, [d0 + 0.5 * 0.5 * d1, d1], rtol=1e-6)


def test_which_algorithms_use_attention_and_the_pn() -> None:
    # the paper's ablations: a-mvp drops the PN, b-mvp the progression cognition's W_g
    table = {a: (registry.uses_attention(a), registry.uses_pn(a)) for a in registry.PEPCRL_FAMILY}
    assert table == {"pepcrl": (True, True), "a-mvp": (True, False), "b-mvp": (False, True)}
    for algo in (*ALGOS, "greedy", "random"):
        assert not registry.uses_attention(algo) and not registry.uses_pn(algo)


def test_t3omvp_qmix_loss_by_hand_and_the_hard_target_copy(monkeypatch):
    """T3OMVP's step with the optimizer held still and target networks unlike the online
    ones: y = mean_n(r_n)·scale + γ^K·(1 - done)·Q'_tot(max_a Q'_n(s', a), g'), Q_tot of
    the logged joint turns from the online agent and mixer, loss mean ½(y - Q_tot)², whose
    gradient the learner's is; the figures are each pursuer's row-block means. The
    targets are copied from the online networks every ``target_update_every`` steps and
    left alone in between."""
    from pepcrl_tools.agents import t3omvp as mod

    learner, _ = filled_learner("t3omvp", algo_cfg=mod.Config(target_update_every=3),
                                dqn_kw={"grad_clip": None})
    g = torch.Generator().manual_seed(4)
    with torch.no_grad():
        for net in (learner.agent_target, learner.mixer_target):
            for p in net.parameters():
                p.add_(torch.randn(p.shape, generator=g) * 0.3)
    monkeypatch.setattr(learner.opt, "step", lambda: None)
    monkeypatch.setattr(learner.feature_opt, "step", lambda: None)
    n, per = 3, learner.draw_size()
    pos, t = learner.buffer.draw(learner.rng, n, per)
    jb = learner.buffer.sample_rows(pos, t)
    jb.rows.terminated[1] = True
    with torch.no_grad():
        nxt = learner.states(jb, next_state=True, grad=False)
        tok2 = gathered(*learner.batch_table(jb, next_state=True, route=nxt.get("route")))
        q2 = learner.agent_target(tok2, nxt["f"]).max(dim=2).values
        boot = learner.mixer_target(q2, nxt["g"]).numpy().astype(np.float64)
    team = jb.joint_reward.astype(np.float64).mean(1) * learner.spec.dqn.reward_scale
    y = team + _disc(learner, jb) * (~jb.rows.terminated) * boot
    assert y[1] == pytest.approx(team[1])
    now = learner.states(jb, next_state=False, grad=True)
    tok = gathered(*learner.batch_table(jb, next_state=False, route=now.get("route")))
    q = learner.agent(tok, now["f"])  # the module itself: the learner runs AgentMath
    chosen = q.gather(2, torch.from_numpy(jb.joint_action)[..., None])[..., 0]
    q_tot = learner.mixer(chosen, now["g"])
    rows = 0.5 * (torch.from_numpy(y).float() - q_tot).pow(2)
    want = torch.autograd.grad(rows.mean(), learner.params, allow_unused=True)
    target_before = [p.clone() for p in learner.agent_target.parameters()]
    out = learner.gradient_step(jb, per)
    for prm, w in zip(learner.params, want, strict=True):
        if w is not None:  # the learner's products differ from the module's in rounding
            scale = float(w.abs().max())
            torch.testing.assert_close(prm.grad, w, rtol=1e-4, atol=1e-5 + 1e-4 * scale)
    by_agent = rows.detach().numpy().reshape(n, per).mean(1)
    np.testing.assert_allclose(out["critic"], by_agent, rtol=1e-4, atol=1e-6)
    td = np.abs(y - q_tot.detach().numpy()).reshape(n, per).mean(1)
    np.testing.assert_allclose(out["td_abs"], td, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(out["q_tot"], q_tot.detach().numpy().reshape(n, per).mean(1),
                               rtol=1e-5, atol=1e-6)  # fmt: skip
    # steps 1 and 2 leave the targets alone, step 3 copies the online networks
    for k in (2, 3):
        learner.gradient_step(jb, per)
        same = all(torch.equal(a, b) for a, b in
                   zip(learner.agent_target.parameters(), target_before, strict=True))  # fmt: skip
        copied = all(torch.equal(a, b) for a, b in zip(
            [*learner.agent_target.parameters(), *learner.mixer_target.parameters()],
            [*learner.agent.parameters(), *learner.mixer.parameters()], strict=True))  # fmt: skip
        assert (same, copied) == ((True, False) if k == 2 else (False, True))
