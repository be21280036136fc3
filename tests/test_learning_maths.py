"""The learning maths of Algorithm 1 on cases where a wrong line changes the answer.

Each test sets up what a plausible bug would need to hide behind and takes it away:
a target network that differs from the online one, non-uniform IS weights, γ ≠ 1,
terminated and live rows in one batch, a soft update that visibly moves θ', and PN
probabilities far from uniform. The values are computed here, from the networks'
own forward passes, independently of the learner's loss code.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from spies import spy

from pepcrl_tools.agents.config import CognitionConfig, DQNConfig, PNConfig, TrainConfig
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.pepcrl import LearnerSpec, PEPCRLLearner
from pepcrl_tools.agents.train import run_episode
from pepcrl_tools.testing.fake_world import CountingFakeWorld

N, B = 3, 4
SMALL_COG = CognitionConfig(
    conv_channels=(4,), feature_hidden=16, feature_dim=8, n_heads=2, key_dim=4
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _learner(
    algo: str = "pepcrl",
    *,
    dqn: DQNConfig | None = None,
    pn: PNConfig | None = None,
    cognition: CognitionConfig = SMALL_COG,
    **train,
) -> tuple[PEPCRLLearner, CountingFakeWorld]:
    env = CountingFakeWorld(max_steps=12)
    args = dict(algo=algo, epochs=5, max_cap=6, updates_per_epoch=3, seed=3)
    args.update(train)
    spec = LearnerSpec(
        n_pursuers=env.scenario.n_pursuers,
        n_evaders=env.scenario.n_evaders,
        cognition=cognition,
        dqn=dqn or DQNConfig(hidden=(8,), batch_size=B, gamma=0.7, tau=0.3, lr=1e-2),
        pn=pn or PNConfig(hidden=16, embed_dim=8, theta_proj_dim=16, personal_set_size=5, k=2),
        train=TrainConfig(**args),
    )
    return PEPCRLLearner(spec, MapEncoding.from_network(env.network)), env


def _filled(learner: PEPCRLLearner, env: CountingFakeWorld, episodes: int = 2) -> None:
    for i in range(episodes):
        res = run_episode(
            env, learner.policy, seed=10 + i, epsilon=1.0, rngs=learner.explore_rngs(0, i)
        )
        learner.buffer.add_episode(res.arrays)


def _perturb_target(learner: PEPCRLLearner) -> None:
    """Make θ' differ from θ (they are equal at initialisation)."""
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in learner.q_target.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.5)
    for a, b in zip(learner.q_target.parameters(), learner.q_net.parameters(), strict=True):
        assert not torch.allclose(a, b)


def _batch(learner: PEPCRLLearner):
    """B rows per agent from agent n's own entries, half of them terminated."""
    agents = learner.buffer.entry_agents()
    lengths = learner.buffer.entry_lengths()
    rng = np.random.default_rng(1)
    pos = np.concatenate(
        [rng.choice(np.flatnonzero((agents == n) & (lengths > 0)), size=B) for n in range(N)]
    )
    t = np.floor(rng.random(len(pos)) * lengths[pos]).astype(np.int64)
    batch = learner.buffer.gather(pos, t)
    term = np.tile(np.array([True, False] * (B // 2)), N)
    return dataclasses.replace(batch, terminated=term)


def _hand_delta(learner: PEPCRLLearner, batch) -> torch.Tensor:
    """δ = r·scale + γ^K·(1 - terminated)·max_a Q'(s', a) - Q(s, a), from the networks,
    K the transition's length in steps (``discount='step'``; K = 1 for 'decision')."""
    dqn = learner.spec.dqn
    with torch.no_grad():
        s = learner._batch_states(batch, next_state=False, grad=False).view(N, B, -1)
        s2 = learner._batch_states(batch, next_state=True, grad=False).view(N, B, -1)
        q_sa = learner.q_net(s).gather(2, torch.from_numpy(batch.action).view(N, B, 1))[..., 0]
        boot = learner.q_target(s2).max(dim=2).values
        live = torch.from_numpy(~batch.terminated).float().view(N, B)
        r = torch.from_numpy(batch.reward).view(N, B) * dqn.reward_scale
        k = batch.duration if dqn.discount == "step" else np.ones_like(batch.duration)
        disc = torch.from_numpy(np.array([dqn.gamma**int(x) for x in k], np.float32)).view(N, B)
        return r + disc * live * boot - q_sa


def test_junction_transitions_discount_per_step_inside_and_gamma_k_after():
    """discount='step': a K-step transition's reward is Σ γ^k r_k, its bootstrap γ^K."""
    from pepcrl_tools.agents.buffer import decision_segments

    dqn = DQNConfig(hidden=(8,), batch_size=B, gamma=0.7, tau=0.3, lr=1e-2, discount="step")
    learner, env = _learner(dqn=dqn)
    _filled(learner, env)
    ep = next(iter(learner.buffer._episodes.values()))
    gamma = learner.spec.dqn.gamma
    for n in range(N):
        seg = decision_segments(ep, n, "junction", step_gamma=gamma)
        plain = decision_segments(ep, n, "junction")
        for a, z, got, raw in zip(seg.start, seg.end, seg.reward, plain.reward, strict=True):
            want = sum(gamma**k * float(ep.rewards[a + k, n]) for k in range(z - a))
            assert got == pytest.approx(want, rel=1e-5)
            assert raw == pytest.approx(float(ep.rewards[a:z, n].sum()), rel=1e-5)
    batch = _batch(learner)
    assert len(set(batch.duration.tolist())) > 1  # transitions of several lengths
    _perturb_target(learner)
    _, delta = learner.td_loss(batch, torch.ones(N, B), grad=False)
    torch.testing.assert_close(delta, _hand_delta(learner, batch))


def test_td_error_bootstraps_from_the_target_network_with_the_right_sign():
    learner, env = _learner()
    _filled(learner, env)
    _perturb_target(learner)
    batch = _batch(learner)
    expected = _hand_delta(learner, batch)
    _, delta = learner.td_loss(batch, torch.ones(N, B), grad=False)
    torch.testing.assert_close(delta, expected)
    # the online network would give another answer here, so the check above has teeth
    with torch.no_grad():
        s2 = learner._batch_states(batch, next_state=True, grad=False).view(N, B, -1)
        online = learner.q_net(s2).max(dim=2).values
        target = learner.q_target(s2).max(dim=2).values
    assert not torch.allclose(online, target)


def test_td_loss_is_the_importance_weighted_half_square():
    learner, env = _learner()
    _filled(learner, env)
    _perturb_target(learner)
    batch = _batch(learner)
    w = torch.linspace(0.1, 1.0, N * B).view(N, B)
    loss, _ = learner.td_loss(batch, w, grad=False)
    delta = _hand_delta(learner, batch)
    torch.testing.assert_close(loss, (0.5 * w * delta.pow(2)).mean(dim=1))
    unweighted, _ = learner.td_loss(batch, torch.ones(N, B), grad=False)
    assert not torch.allclose(loss, unweighted)


def test_gradient_step_moves_theta_prime_by_tau():
    learner, env = _learner()
    _filled(learner, env)
    _perturb_target(learner)
    tau = learner.spec.dqn.tau
    before = [p.detach().clone() for p in learner.q_target.parameters()]
    learner.gradient_step(_batch(learner), torch.ones(N, B))
    for old, new, online in zip(
        before, learner.q_target.parameters(), learner.q_net.parameters(), strict=True
    ):
        torch.testing.assert_close(new.detach(), tau * online.detach() + (1 - tau) * old)
        assert not torch.allclose(new.detach(), old)


def test_gradient_step_follows_the_weighted_loss_gradient():
    """One SGD-like check: the applied Adam step's direction starts from the weighted
    loss's gradient, so with all weight on one row the others' rows do not matter."""
    learner, env = _learner(dqn=DQNConfig(hidden=(8,), batch_size=B, gamma=0.7, grad_clip=None))
    _filled(learner, env)
    batch = _batch(learner)
    w = torch.zeros(N, B)
    w[:, 0] = 1.0
    loss, _ = learner.td_loss(batch, w, grad=True)
    learner.q_opt.zero_grad(set_to_none=True)
    loss.sum().backward()
    g_weighted = [p.grad.clone() for p in learner.q_net.parameters()]
    # change every other row's reward: the gradient must not move
    r = batch.reward.copy()
    r[np.arange(N * B) % B != 0] += 1000.0
    loss2, _ = learner.td_loss(dataclasses.replace(batch, reward=r), w, grad=True)
    learner.q_opt.zero_grad(set_to_none=True)
    loss2.sum().backward()
    for a, p in zip(g_weighted, learner.q_net.parameters(), strict=True):
        torch.testing.assert_close(a, p.grad)


def _peaked_update(learner: PEPCRLLearner, monkeypatch, top: np.ndarray):
    """Run Algorithm 1 with PN scores that put almost all probability on ``top[n]``."""
    g = len(learner.buffer)

    def scores() -> np.ndarray:
        s = np.zeros((N, g), np.float32)
        s[np.arange(N), top] = 1.0
        return s

    monkeypatch.setattr(learner, "score_buffer", scores)
    gathered: list[np.ndarray] = []
    weights: list[torch.Tensor] = []
    real_gather, real_step = learner.buffer.gather, learner.gradient_step

    def gather(positions, steps):
        gathered.append(np.asarray(positions).reshape(N, -1).copy())
        return real_gather(positions, steps)

    def step(batch, w_NB):
        weights.append(w_NB.clone())
        return real_step(batch, w_NB)

    monkeypatch.setattr(learner.buffer, "gather", gather)
    monkeypatch.setattr(learner, "gradient_step", step)
    record = learner.update(learner.spec.train.epochs - 1)  # β = 1: no flattening
    return record, gathered, weights


@pytest.mark.parametrize("pool", ["all", "own"])
def test_personal_sets_follow_the_logged_pn_probabilities(monkeypatch, pool):
    learner, env = _learner(
        pn=PNConfig(
            hidden=16, embed_dim=8, theta_proj_dim=16, personal_set_size=40, k=2,
            personal_pool=pool,
        ),
        max_cap=6,
        updates_per_epoch=4,
    )  # fmt: skip
    _filled(learner, env)
    agents = learner.buffer.entry_agents()
    # a peak each agent may draw: with 'own', one of its own entries
    top = np.array([0, 3, 5]) if pool == "all" else np.array([
        np.flatnonzero(agents == n)[-1] for n in range(N)
    ])  # fmt: skip
    record, gathered, weights = _peaked_update(learner, monkeypatch, top)
    ids = learner.buffer.entry_ids()
    # the logged probabilities are the peaked ones ...
    assert (record.probabilities.argmax(axis=1) == top).all()
    assert (record.probabilities[np.arange(N), top] > 0.99).all()
    # ... and the draws follow them: P(top) > 0.99, uniform would give 1/6
    share = (record.chosen_ids == ids[top][:, None]).mean(axis=1)
    assert (share > 0.9).all(), share
    # every training row of agent n comes from agent n's personal set
    chosen_pos = np.searchsorted(ids, record.chosen_ids)
    for pos_NB in gathered:
        for n in range(N):
            assert set(pos_NB[n].tolist()) <= set(chosen_pos[n].tolist())
    # and carries that entry's logged IS weight
    for pos_NB, w_NB in zip(gathered, weights, strict=True):
        expected = record.is_weights[np.arange(N)[:, None], pos_NB]
        np.testing.assert_allclose(w_NB.numpy(), expected, rtol=1e-6)
    assert not np.allclose(record.is_weights, 1.0)
    if pool == "own":  # nothing outside an agent's own entries can be drawn
        own = agents[None, :] == np.arange(N)[:, None]
        assert (record.probabilities[~own] == 0).all()
        np.testing.assert_allclose(record.probabilities.sum(axis=1), 1.0)
        assert (agents[chosen_pos] == np.arange(N)[:, None]).all()


def test_a_mvp_samples_uniformly_with_unit_weights(monkeypatch):
    learner, env = _learner(
        "a-mvp",
        pn=PNConfig(
            hidden=16, embed_dim=8, theta_proj_dim=16, personal_set_size=600, k=2,
            personal_pool="all",
        ),
    )  # fmt: skip
    _filled(learner, env)
    record = learner.update(0)
    g = len(learner.buffer)
    np.testing.assert_allclose(record.probabilities, 1.0 / g)
    np.testing.assert_allclose(record.is_weights, 1.0)
    ids = learner.buffer.entry_ids()
    counts = (record.chosen_ids[:, :, None] == ids[None, None, :]).sum(axis=1)
    # 600 draws over 6 entries: each count within 100 ± 40 (> 4 SD)
    assert (np.abs(counts - 100) < 40).all(), counts


def test_eq10_mean_normalised_weights_hand_case():
    from pepcrl_tools.agents.priorities import importance_weights

    p = np.array([0.5, 0.25, 0.25])
    raw = np.array([1.5**-0.5, 0.75**-0.5, 0.75**-0.5])  # (3 · P)^-0.5
    expected = raw / (0.5 * raw[0] + 0.25 * raw[1] + 0.25 * raw[2])
    w = importance_weights(p, capacity=3, lam=0.5, normalization="mean")
    np.testing.assert_allclose(w, expected)
    assert (p * w).sum() == pytest.approx(1.0)  # a sampled row weighs 1 on average
    np.testing.assert_allclose(
        importance_weights(p, capacity=3, lam=0.5, normalization="max"), raw / raw.max()
    )


def test_old_pn_configs_read_as_max_normalised():
    cfg = PNConfig.from_dict({"beta0": 0.01})
    assert cfg.is_normalization == "max" and PNConfig().is_normalization == "mean"
    assert cfg.personal_pool == "all" == PNConfig().personal_pool


def test_a_mvp_own_pool_is_uniform_over_each_agents_entries():
    learner, env = _learner(
        "a-mvp",
        pn=PNConfig(
            hidden=16, embed_dim=8, theta_proj_dim=16, personal_set_size=50, personal_pool="own"
        ),
    )
    _filled(learner, env)
    record = learner.update(0)
    agents = learner.buffer.entry_agents()
    own = agents[None, :] == np.arange(N)[:, None]
    np.testing.assert_allclose(record.probabilities[own], 1.0 / own[0].sum())
    assert (record.probabilities[~own] == 0).all()
    ids = learner.buffer.entry_ids()
    for n in range(N):
        assert set(record.chosen_ids[n].tolist()) <= set(ids[agents == n].tolist())

    # an agent with no entry of its own in G draws from all of G
    real_agents = learner.buffer.entry_agents
    none_of_2 = np.where(agents == 2, 0, agents)
    learner.buffer.entry_agents = lambda: none_of_2  # type: ignore[method-assign]
    try:
        record = learner.update(0)
    finally:
        learner.buffer.entry_agents = real_agents  # type: ignore[method-assign]
    np.testing.assert_allclose(record.probabilities[2], 1.0 / len(agents))
    mine = none_of_2 == 0
    np.testing.assert_allclose(record.probabilities[0][mine], 1.0 / mine.sum())


def test_priority_edge_cases_mutmut_left_open():
    """Cases a mutation run showed no test held (benchmarks/mutmut_run.sh)."""
    from pepcrl_tools.agents.priorities import anneal_beta, importance_weights, minmax_priorities

    # one entry: its priority is ζ (no span), not an error
    np.testing.assert_allclose(minmax_priorities(np.array([3.0]), zeta=0.25), [0.25])
    with pytest.raises(ValueError):
        minmax_priorities(np.zeros(0), zeta=0.1)
    # β at one epoch is 1; over two epochs it runs from β0 to 1
    assert anneal_beta(0, 1, 0.01) == 1.0
    assert anneal_beta(0, 2, 0.01) == pytest.approx(0.01) and anneal_beta(1, 2, 0.01) == 1.0
    # rows of P (one per agent) are normalised each on its own
    p = np.array([[0.5, 0.25, 0.25], [0.25, 0.25, 0.5]])
    w = importance_weights(p, capacity=3, lam=0.5, normalization="mean")
    np.testing.assert_allclose((p * w).sum(axis=1), 1.0)
    np.testing.assert_allclose(w[0], importance_weights(p[0], 3, 0.5, "mean"))


def test_reward_inputs_must_line_up():
    from pepcrl_tools.sim.reward import pursuit_rewards

    with pytest.raises(ValueError):  # one distance short: no silent truncation
        pursuit_rewards(step=3, targets=[0, 0], captured_now=[False], d_prev=[10.0, 9.0],
                        d_now=[8.0], capture_reward=400.0, time_penalty=0.02,
                        distance_gain=5.0)  # fmt: skip


def test_priorities_and_max_weights_work_row_by_row_and_on_small_spans():
    from pepcrl_tools.agents.priorities import importance_weights, minmax_priorities

    s = np.array([[0.0, 0.5, 0.25], [4.0, 2.0, 3.0]])  # a span below 1, and one above
    np.testing.assert_allclose(minmax_priorities(s, zeta=0.0), [[0.0, 1.0, 0.5], [1.0, 0.0, 0.5]])
    p = np.array([[0.5, 0.25, 0.25], [0.1, 0.1, 0.8]])
    w = importance_weights(p, capacity=3, lam=0.5, normalization="max")
    np.testing.assert_allclose(w.max(axis=1), 1.0)
    np.testing.assert_allclose(w[1], importance_weights(p[1], 3, 0.5, "max"))


# --- cases a mutation run over agents/pepcrl.py showed no test held (benchmarks/mutmut_run.sh)
def test_pn_loss_is_eq7_at_its_target_scale():
    """(1/N) Σ_n mean_i [(PN(E_i, θ_n) - Δr_n)·scale]², from the logged predictions and
    Δr; a second PN step recomputes the loss (a second backward through the first
    step's graph would fail) and lowers it."""
    pn = PNConfig(hidden=16, embed_dim=8, theta_proj_dim=16, personal_set_size=5, k=2,
                  target_scale=0.5, lr=1e-2)  # fmt: skip
    learner, env = _learner(pn=pn)
    _filled(learner, env)
    upd = learner.update(1)
    before = [p.detach().clone() for p in learner.pn.parameters()]
    test = np.array([3.0, -1.0, 0.5])
    base = np.array([1.0, 1.0, 1.0])
    rec = learner.update_pn(test, base, steps=2)
    assert rec is not None and rec.epoch == 1
    np.testing.assert_allclose(rec.delta_r, test - base)
    np.testing.assert_array_equal(rec.test_reward, test)
    np.testing.assert_array_equal(rec.base_reward, base)
    np.testing.assert_array_equal(rec.chosen_ids, upd.chosen_ids)
    assert rec.predictions.shape == upd.chosen_ids.shape and rec.predictions.dtype == np.float32
    # the update is attributed once: a second call has nothing pending
    assert learner.update_pn(test, base) is None
    err = (rec.predictions - rec.delta_r[:, None]) * 0.5
    assert rec.loss == pytest.approx(float((err**2).mean(axis=1).mean()), rel=1e-5)
    assert rec.loss_after < rec.loss
    moved = [not torch.equal(a, b) for a, b in zip(before, learner.pn.parameters(), strict=True)]
    assert any(moved)


def test_gradient_clip_is_per_agent_to_its_norm():
    """Agent n's gradient over all its parameters is scaled to norm min(|g_n|, clip); an
    agent under the clip keeps its gradient as it is."""
    learner, _ = _learner(dqn=DQNConfig(hidden=(8,), batch_size=B, lr=1e-2, grad_clip=1.0))
    g = torch.Generator().manual_seed(4)
    params = list(learner.q_net.parameters())
    for p in params:
        p.grad = torch.randn(p.shape, generator=g)
    # agent 0 far above the clip, agent 1 below it, agent 2 a little above
    for p in params:
        p.grad[0] *= 10.0
        p.grad[1] *= 0.01
    raw = [p.grad.clone() for p in params]
    norm = torch.stack([sum(r[n].pow(2).sum() for r in raw) for n in range(N)]).sqrt()
    assert norm[0] > 1.0 > norm[1] and norm[2] > 1.0
    learner._clip_per_agent()
    after = torch.stack([sum(p.grad[n].pow(2).sum() for p in params) for n in range(N)]).sqrt()
    expected = torch.minimum(norm, torch.ones(N))
    np.testing.assert_allclose(after.numpy(), expected.numpy(), rtol=1e-4)
    for p, r in zip(params, raw, strict=True):  # the direction stays
        np.testing.assert_allclose(p.grad[1].numpy(), r[1].numpy(), rtol=1e-6)
        np.testing.assert_allclose(
            (p.grad[0] * norm[0]).numpy(), r[0].numpy(), rtol=1e-3, atol=1e-6
        )


def test_training_rows_are_drawn_across_each_entrys_transitions(monkeypatch):
    """Algorithm 1's rows: a transition index uniform in [0, length) of the chosen entry,
    never past it, and not just the first."""
    learner, env = _learner(updates_per_epoch=6)
    _filled(learner, env)
    lengths = learner.buffer.entry_lengths()
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    real = learner.buffer.gather

    def gather(positions, steps):
        seen.append((np.asarray(positions).copy(), np.asarray(steps).copy()))
        return real(positions, steps)

    monkeypatch.setattr(learner.buffer, "gather", gather)
    learner.update(1)
    pos = np.concatenate([p for p, _ in seen])
    t = np.concatenate([s for _, s in seen])
    assert len(pos) == 6 * N * B
    assert (t >= 0).all() and (t < lengths[pos]).all()
    long = lengths[pos] >= 3
    assert long.any() and (t[long] > 0).mean() > 0.3
    # each row draws its own offset: rows of one step on entries of the same length do
    # not all sit at the same transition (one shared uniform draw would put them there)
    spread = 0
    for p, s in seen:
        for length in np.unique(lengths[p]):
            same = lengths[p] == length
            if length >= 3 and same.sum() >= 2:
                spread += len(np.unique(s[same])) > 1
    assert spread >= 3


def test_gradient_step_adds_the_weighted_target_loss(monkeypatch):
    """The step's gradient is that of Σ_n L_TD,n + w·Σ_n L_target,n (w = 2 here), for
    the Q-networks and the cognition module alike (no clip, optimizers held still)."""
    learner, env = _learner(
        cognition=dataclasses.replace(SMALL_COG, target_loss_weight=2.0),
        dqn=DQNConfig(hidden=(8,), batch_size=B, gamma=0.7, tau=0.3, lr=1e-2, grad_clip=None),
    )
    assert learner.trains_targets
    _filled(learner, env)
    batch = _batch(learner)
    w = torch.rand(N, B, generator=torch.Generator().manual_seed(2)) + 0.5
    monkeypatch.setattr(learner.q_opt, "step", lambda: None)
    monkeypatch.setattr(learner.cog_opt, "step", lambda: None)
    params = [*learner.q_net.parameters(), *learner.cognition.parameters()]
    ret_loss, ret_td, ret_tgt = learner.gradient_step(batch, w)
    got = [None if p.grad is None else p.grad.clone() for p in params]
    for p in params:
        p.grad = None
    loss_N, delta_NB, tgt_N = learner._losses(batch, w, grad=True, targets=True)
    assert tgt_N is not None and float(tgt_N.detach().sum()) > 0
    # what the step returns for the log: per agent, its loss, mean |δ| and target loss
    np.testing.assert_allclose(ret_loss, loss_N.detach().numpy(), rtol=1e-6)
    np.testing.assert_allclose(ret_td, delta_NB.abs().mean(1).numpy(), rtol=1e-6)
    np.testing.assert_allclose(ret_tgt, tgt_N.detach().numpy(), rtol=1e-6)
    assert len(set(ret_td.tolist())) == N  # one figure per agent, not one for all
    (loss_N.sum() + 2.0 * tgt_N.sum()).backward()
    # (θ' = θ at initialisation and θ is held still, so the soft update moved nothing)
    for p, g in zip(params, got, strict=True):
        if p.grad is None:
            assert g is None or not g.any()
            continue
        assert g is not None
        torch.testing.assert_close(g, p.grad, rtol=1e-5, atol=1e-7)
    n_q = len(list(learner.q_net.parameters()))
    assert any(g is not None and bool(g.any()) for g in got[n_q:])  # the cognition's too


@pytest.mark.parametrize(("algo", "steps"), [("pepcrl", 4), ("a-mvp", 4), ("pepcrl", 1)])
def test_update_record_holds_what_each_gradient_step_returned(monkeypatch, algo, steps):
    """The logged update is the learner's own: first, last and mean TD loss, mean |δ| and
    target loss over the steps as ``gradient_step`` returned them, per agent; the chosen
    ids are G's ids at the drawn positions, the same ones the PN update is armed with."""
    learner, env = _learner(algo, updates_per_epoch=steps)
    _filled(learner, env)
    calls = spy(monkeypatch, learner, "gradient_step")
    record = learner.update(2)
    returned = [out for _, out in calls]
    assert len(returned) == record.gradient_steps == steps
    loss = np.stack([r[0] for r in returned])
    td = np.stack([r[1] for r in returned])
    tgt = np.stack([r[2] for r in returned])
    assert steps == 1 or not np.allclose(loss[0], loss[-1])  # the steps moved θ
    np.testing.assert_array_equal(record.dqn_loss_first, loss[0])
    np.testing.assert_array_equal(record.dqn_loss_last, loss[-1])
    np.testing.assert_allclose(record.dqn_loss, loss.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(record.td_abs_mean, td.mean(axis=0), rtol=1e-6)
    np.testing.assert_allclose(record.target_loss, tgt.mean(axis=0), rtol=1e-6)
    for a in (record.dqn_loss, record.td_abs_mean, record.target_loss, record.dqn_loss_first):
        assert a.shape == (N,) and a.dtype == np.float32
    assert record.algo == algo and record.epoch == 2
    np.testing.assert_array_equal(record.entry_agents, learner.buffer.entry_agents())
    ids = learner.buffer.entry_ids()
    assert set(record.chosen_ids.ravel().tolist()) <= set(ids.tolist())
    assert record.pn_scores.shape == (N, len(ids)) and record.pn_scores.dtype == np.float32
    if algo == "a-mvp":
        assert np.isnan(record.pn_scores).all() and learner._pending is None
        return
    assert np.isfinite(record.pn_scores).all()
    p = learner._pending
    assert p is not None and p.epoch == 2
    np.testing.assert_array_equal(p.chosen_ids_NK, record.chosen_ids)
    np.testing.assert_array_equal(ids[p.chosen_pos_NK], record.chosen_ids)
    # each (agent, draw) points at its own entry's PN features
    uniq = np.unique(p.chosen_pos_NK)
    assert p.n_unique == len(uniq)
    np.testing.assert_array_equal(uniq[p.pair_index_NK], p.chosen_pos_NK)


def test_pn_experience_code_is_the_mean_of_each_entrys_encoded_transitions():
    """E_i: the mean over entry i's rows of the encoder's output (entries of 1, 2 and 3
    rows, one with none: zeros), so an entry's length does not scale its code."""
    learner, _ = _learner()
    pn = learner.pn
    g = torch.Generator().manual_seed(4)
    feats = torch.randn(6, pn.exp_encoder[0].in_features, generator=g)
    seg = torch.tensor([0, 2, 2, 3, 3, 3])
    with torch.no_grad():
        e = pn.encode_experiences(feats, seg, 5)
        z = pn.exp_encoder(feats)
    assert e.shape == (5, z.shape[1])
    torch.testing.assert_close(e[0], z[0])
    torch.testing.assert_close(e[2], z[1:3].mean(0))
    torch.testing.assert_close(e[3], z[3:6].mean(0))
    assert not e[1].any() and not e[4].any()


def test_pn_scores_are_in_reward_units_whatever_its_target_scale():
    """The PN's head works at Δr·target_scale; its scores are divided back to Δr, so the
    same weights with half the scale score twice as much (and eq. 7 compares them with
    Δr in its own units)."""

    def scores(scale: float) -> np.ndarray:
        pn = PNConfig(hidden=16, embed_dim=8, theta_proj_dim=16, personal_set_size=5, k=2,
                      target_scale=scale)  # fmt: skip
        learner, env = _learner(pn=pn)
        _filled(learner, env)
        return learner.score_buffer()

    one, half = scores(1.0), scores(0.5)
    assert np.abs(one).max() > 1e-4
    np.testing.assert_allclose(half, 2.0 * one, rtol=1e-5, atol=1e-7)


def test_exploration_streams_differ_by_agent_epoch_episode_and_seed():
    """Each pursuer's ε-greedy RNG for one episode is its own: the same arguments give the
    same stream (a resumed run explores as the uninterrupted one), and changing the
    agent, the epoch, the episode or the master seed changes it."""
    learner, _ = _learner(seed=3)
    other, _ = _learner(seed=4)

    def draws(rngs: list[np.random.Generator]) -> list[tuple[float, ...]]:
        return [tuple(r.random(4).tolist()) for r in rngs]

    base = draws(learner.explore_rngs(2, 1))
    assert base == draws(learner.explore_rngs(2, 1))
    assert len(set(base)) == N  # one stream per agent
    for changed in (learner.explore_rngs(3, 1), learner.explore_rngs(2, 0),
                    other.explore_rngs(2, 1)):  # fmt: skip
        assert not set(draws(changed)) & set(base)


@pytest.mark.parametrize("discount", ["step", "decision"])
def test_learners_buffer_sums_rewards_with_its_discount_and_scales_the_pn_rewards(discount):
    """The learner's G: a transition's reward is Σ_j γ^j r_(t0+j) over its steps under
    discount 'step' (then γ^K on the bootstrap) and the plain sum under 'decision'; the
    PN's reward feature is that sum times ``PNConfig.reward_scale`` (0.5 here, not the
    default), worked out from the episode's per-step rewards."""
    dqn = DQNConfig(hidden=(8,), batch_size=B, gamma=0.7, tau=0.3, lr=1e-2, discount=discount)
    pn = PNConfig(hidden=16, embed_dim=8, theta_proj_dim=16, personal_set_size=5, k=2,
                  reward_scale=0.5)  # fmt: skip
    learner, env = _learner(dqn=dqn, pn=pn)
    res = run_episode(env, learner.policy, seed=10, epsilon=1.0, rngs=learner.explore_rngs(0, 0))
    learner.buffer.add_episode(res.arrays)
    rewards = res.arrays.rewards  # (T, N) per step
    lengths = learner.buffer.entry_lengths()
    feats, seg = learner.buffer.pn_features()
    long = 0
    for pos in range(len(lengths)):
        steps = np.arange(lengths[pos])
        batch = learner.buffer.gather(np.full(len(steps), pos), steps)
        t0 = learner.buffer._entries[pos].segments.start
        agent = int(learner.buffer.entry_agents()[pos])
        for k, (a, d) in enumerate(zip(t0.tolist(), batch.duration.tolist(), strict=True)):
            r = rewards[a : a + d, agent].astype(np.float64)
            w = 0.7 ** np.arange(d) if discount == "step" else np.ones(d)
            assert batch.reward[k] == pytest.approx(float((w * r).sum()), rel=1e-5, abs=1e-6)
            long += d > 1 and bool(np.abs(r[1:]).sum() > 0)
        np.testing.assert_allclose(feats[seg == pos, -2], batch.reward * 0.5, rtol=1e-6)
    assert long > 0  # some multi-step transition with rewards after its first step


def test_epsilon_falls_linearly_to_its_floor_over_the_decay_epochs():
    """ε(e) = start + min(1, e / decay)·(end - start): by hand at, before, past and beyond
    the decay (mutmut: no test read the schedule's values); decay 0 or 1: the floor from
    the epoch it reaches."""
    d = DQNConfig(eps_start=0.9, eps_end=0.1, eps_decay_epochs=4)
    got = [d.epsilon(e) for e in (0, 1, 2, 4, 9)]
    assert got == pytest.approx([0.9, 0.7, 0.5, 0.1, 0.1])
    assert DQNConfig(eps_start=0.9, eps_end=0.1, eps_decay_epochs=0).epsilon(0) == 0.1
    one = DQNConfig(eps_start=0.9, eps_end=0.1, eps_decay_epochs=1)
    assert [one.epsilon(0), one.epsilon(1)] == pytest.approx([0.9, 0.1])
