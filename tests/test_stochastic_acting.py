"""How the actor baselines explore: the NumPy softmax, the Gumbel-max draw of DDPG, MADDPG
and TD3-DMAP, PPO's inverse-CDF turns, and PPO's logged ratio diagnostics, each on cases
where a wrong line changes the answer (a probability off, a row reading another row's
RNG, a draw consumed twice, ρ = 1 hiding a sign)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from test_baselines import _constant_head, filled_learner

from pepcrl_tools.agents.baseline_policy import gumbel_max, softmax_np

pytestmark = pytest.mark.usefixtures("one_torch_thread")

PROBS = np.array([0.2, 0.5, 0.3])


def test_softmax_np_by_hand_and_safe_for_large_logits():
    x = np.array([[1.0, 2.0, 3.0], [1000.0, 1001.0, 999.0], [-5.0, -5.0, -5.0]])
    got = softmax_np(x)
    assert got.dtype == np.float32 and np.isfinite(got).all()
    e = np.exp([1.0, 2.0, 3.0])
    np.testing.assert_allclose(got[0], e / e.sum(), rtol=1e-6)
    e = np.exp([1.0, 2.0, 0.0])  # shifted by its maximum: exp(1000) would overflow
    np.testing.assert_allclose(got[1], e / e.sum(), rtol=1e-6)
    np.testing.assert_allclose(got[2], 1.0 / 3.0, rtol=1e-6)


def test_gumbel_max_draws_softmax_turns_each_row_from_its_own_rng():
    """Row n's turn follows softmax(logits_n) (frequencies over 6,000 rows within 0.02,
    about 3 standard errors), comes from rngs[n] alone (the same row with a twin of
    that RNG gives the same turn), and takes one uniform per turn from it."""
    rows = 6000
    logits = np.tile(np.log(PROBS) + 7.0, (rows, 1))  # softmax ignores the shift
    got = gumbel_max(logits, [np.random.default_rng(i) for i in range(rows)])
    assert got.dtype == np.int64 and got.shape == (rows,)
    freq = np.bincount(got, minlength=3) / rows
    np.testing.assert_allclose(freq, PROBS, atol=0.02)
    # a row whose logits favour turn 2 almost surely, beside rows that favour turn 0
    mixed = np.array([[9.0, 0.0, 0.0], [0.0, 0.0, 9.0], [9.0, 0.0, 0.0]])
    rngs = [np.random.default_rng(s) for s in (5, 6, 7)]
    out = gumbel_max(mixed, rngs)
    for n, seed in enumerate((5, 6, 7)):
        twin = np.random.default_rng(seed)
        assert out[n] == gumbel_max(mixed[n : n + 1], [twin])[0]
        assert rngs[n].random() == twin.random()  # both consumed 3 uniforms
    assert out.tolist() == [0, 2, 0]


class _Uniform:
    """An RNG stand-in whose next ``random()`` is a chosen number."""

    def __init__(self, *u: float) -> None:
        self.u = list(u)

    def random(self) -> float:
        return self.u.pop(0)


def _ppo_with_probs():
    learner, env = filled_learner("ppo", episodes=1)
    _constant_head(learner.actor, None, np.log(PROBS).tolist())
    learner.policy.refresh()
    frame = env.reset(3)
    learner.policy.reset(3)
    return learner, frame


def test_ppo_samples_each_turn_from_the_actors_probabilities():
    """Exploring, pursuer n's turn is the inverse CDF of the actor's probabilities at its
    RNG's uniform u: 0 below 0.2, 1 in [0.2, 0.7), 2 above, flagged explored where it is
    not the most likely turn (1). Not exploring: the most likely turn."""
    learner, frame = _ppo_with_probs()
    greedy = learner.policy.act(frame)
    np.testing.assert_allclose(greedy.action_probs, np.tile(PROBS, (3, 1)), rtol=1e-5)
    assert greedy.actions.tolist() == [1, 1, 1] and not greedy.explored.any()
    for u, want in (((0.05, 0.25, 0.75), [0, 1, 2]), ((0.19, 0.69, 0.999), [0, 1, 2]),
                    ((0.21, 0.71, 0.0), [1, 2, 0])):  # fmt: skip
        got = learner.policy.act(frame, rngs=[_Uniform(x) for x in u])
        assert got.actions.tolist() == want, u
        assert got.explored.tolist() == [a != 1 for a in want]
    # with real RNGs: one uniform per pursuer, the same inverse CDF
    rngs, twins = learner.explore_rngs(2, 1), learner.explore_rngs(2, 1)
    got = learner.policy.act(frame, rngs=rngs)
    cum = np.cumsum(PROBS)
    want = [int(np.searchsorted(cum, r.random(), side="right")) for r in twins]
    assert got.actions.tolist() == want
    assert [r.random() for r in rngs] == [r.random() for r in twins]


def test_ppo_ratio_diagnostics_by_hand_away_from_rho_1():
    """ρ = 1.2, 1, 1/3 against ε = 0.1: clipped 1, 0, 1; approx KL (ρ - 1) - log ρ."""
    from pepcrl_tools.agents.ppo import ratio_diagnostics

    logp_old = torch.log(torch.tensor([0.5, 0.2, 0.9]))
    logp = torch.log(torch.tensor([0.6, 0.2, 0.3]))
    clipped, kl = ratio_diagnostics(logp, logp_old, 0.1)
    assert clipped.tolist() == [1.0, 0.0, 1.0]
    want = [0.2 - math.log(1.2), 0.0, -2.0 / 3.0 + math.log(3.0)]
    np.testing.assert_allclose(kl.numpy(), want, rtol=1e-5, atol=1e-7)
    assert (kl >= 0).all()
    # the clip edge: |ρ - 1| at exactly ε is not clipped (ρ = 1.25, ε = 0.25, exact in
    # binary)
    clipped, _ = ratio_diagnostics(torch.log(torch.tensor([1.25])), torch.zeros(1), 0.25)
    assert float(torch.exp(torch.log(torch.tensor(1.25)))) == 1.25 and clipped.tolist() == [0.0]


def test_ppo_update_logs_the_ratio_diagnostics_of_its_minibatches(monkeypatch):
    """With the optimizer free to move the actor, later minibatches see ρ ≠ 1: the logged
    clip fraction and approx KL are each pursuer's means of what ``ratio_diagnostics``
    returned, row by row, and not 0."""
    from spies import spy

    from pepcrl_tools.agents import ppo as mod

    cfg = mod.Config(update_epochs=3, minibatches=2, clip=0.01)
    learner, _ = filled_learner("ppo", algo_cfg=cfg, dqn_kw={"lr": 5e-2})
    calls = spy(monkeypatch, mod, "ratio_diagnostics")
    agents = []
    real_sample = learner.buffer.sample_rows
    monkeypatch.setattr(
        learner.buffer, "sample_rows",
        lambda pos, k: agents.append((s := real_sample(pos, k)).rows.agent) or s,
    )  # fmt: skip
    rec = learner.update(1)
    assert len(calls) == 6 == rec.gradient_steps
    mb_agents = agents[1:]  # the first sample is the whole epoch's rows
    for key, i in (("clip_fraction", 0), ("approx_kl", 1)):
        sums, counts = np.zeros(3), np.zeros(3)
        for (_, out), a in zip(calls, mb_agents, strict=True):
            np.add.at(sums, a, out[i].numpy().astype(np.float64))
            np.add.at(counts, a, 1.0)
        np.testing.assert_allclose(rec.extra[key], sums / counts, rtol=1e-5)
        assert rec.extra[key].max() > 0.0
