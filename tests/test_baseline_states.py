"""The baselines' states, initialisation, optimizers and update step, by hand (issue 12,
must-show 6: the mutmut survivors of session 10 in ``baseline`` and ``baseline_policy``).

Every baseline acts on s^n = [t / time_scale, loc_n, loc_target(n), F] and its critic or
mixer on g = [t / time_scale, every loc_n, every evader's loc, captured, F]: the policy
builds them in NumPy for each decision, the learner in torch from G for each gradient
step. Both are checked against the definition, on frames where pursuers target
evader 0, evader 1 and nobody."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from test_baselines import filled_learner

from pepcrl_tools.agents.baseline import actor_critic_parts, seeded_init_all_
from pepcrl_tools.agents.baseline_policy import global_states, local_states

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def by_hand(obs, n: int, time_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(s (N, S), g (G,)) of one observation, from the definition."""
    d = obs.loc.shape[1]
    rows = []
    for i in range(n):
        tgt = int(obs.targets[i])
        loc_t = obs.loc[n + tgt] if tgt >= 0 else np.zeros(d, np.float32)
        rows.append(np.concatenate([[obs.t / time_scale], obs.loc[i], loc_t, obs.feature]))
    g = np.concatenate([[obs.t / time_scale], obs.loc[:n].ravel(), obs.loc[n:].ravel(),
                        obs.captured.astype(np.float32), obs.feature])  # fmt: skip
    return np.array(rows, np.float32), g.astype(np.float32)


def test_acting_states_are_the_definition_and_the_learners_torch_states():
    """One dqn policy observes a fake episode: at each step its s^n and g are the
    definition, and the learner's torch builders (the gradient steps' states) give the
    same from the same arrays. Pursuers target evader 0 and evader 1 along the way, and
    nobody once every evader is captured."""
    learner, env = filled_learner("dqn", episodes=0)
    policy, n, scale = learner.policy, env.scenario.n_pursuers, learner.cfg.time_scale
    frame = env.reset(5)
    policy.reset(5)
    frames = [frame]
    for k in range(12):
        frame = env.step(np.array([k % 3, (k + 1) % 3, 2]), np.zeros(n, np.int64))
        frames.append(frame)
    frames.append(dataclasses.replace(frame, evader_captured=np.ones(2, bool)))
    seen = set()
    for fr in frames:
        obs = policy.observe(fr)
        seen.update(obs.targets.tolist())
        want_s, want_g = by_hand(obs, n, scale)
        np.testing.assert_allclose(obs.states, want_s, rtol=1e-6)
        np.testing.assert_allclose(obs.global_state(n, scale), want_g, rtol=1e-6)
        t = torch.tensor([obs.t])
        lp, le = (torch.from_numpy(obs.loc[None, :n]), torch.from_numpy(obs.loc[None, n:]))
        f = torch.from_numpy(obs.feature[None])
        s = local_states(t, lp, le, f, torch.from_numpy(obs.targets[None]), scale)
        g = global_states(t, lp, le, torch.from_numpy(obs.captured[None]), f, scale)
        np.testing.assert_allclose(s[0].numpy(), want_s, rtol=1e-6)
        np.testing.assert_allclose(g[0].numpy(), want_g, rtol=1e-6)
    assert seen == {-1, 0, 1}  # every branch of loc_target was taken
    assert scale != 1.0  # t / time_scale is told from t · time_scale and from t


def test_torch_states_over_a_batch_take_each_rows_own_targets():
    """local_states on two rows at once: each pursuer's loc_target is its own row's
    target evader's loc (0 with no target), and t / time_scale its row's."""
    loc_p = torch.tensor([[[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]],
                          [[7.0, 8.0], [9.0, 10.0], [11.0, 12.0]]])  # fmt: skip
    loc_e = torch.tensor([[[-1.0, -2.0], [-3.0, -4.0]], [[-5.0, -6.0], [-7.0, -8.0]]])
    f = torch.tensor([[0.5], [0.25]])
    targets = torch.tensor([[1, -1, 0], [0, 1, 1]])
    s = local_states(torch.tensor([40, 80]), loc_p, loc_e, f, targets, 160.0)
    want = torch.tensor([
        [[0.25, 1, 2, -3, -4, 0.5], [0.25, 3, 4, 0, 0, 0.5], [0.25, 5, 6, -1, -2, 0.5]],
        [[0.5, 7, 8, -5, -6, 0.25], [0.5, 9, 10, -7, -8, 0.25], [0.5, 11, 12, -7, -8, 0.25]],
    ])  # fmt: skip
    torch.testing.assert_close(s, want)
    g = global_states(torch.tensor([40, 80]), loc_p, loc_e,
                      torch.tensor([[True, False], [False, True]]), f, 160.0)  # fmt: skip
    torch.testing.assert_close(g[1], torch.tensor(
        [0.5, 7, 8, 9, 10, 11, 12, -5, -6, -7, -8, 0, 1, 0.25]))  # fmt: skip


def test_seeded_init_draws_matrices_within_the_fan_in_bound_and_sets_the_rest():
    """seeded_init_all_: every matrix U(-1/sqrt(fan_in), 1/sqrt(fan_in)) from the
    generator (spread over the interval), LayerNorm weights 1, every other vector 0;
    the same generator seed gives the same parameters."""
    def make(seed: int) -> torch.nn.Module:
        m = torch.nn.Sequential(torch.nn.Linear(9, 40), torch.nn.LayerNorm(40),
                                torch.nn.Linear(40, 3))  # fmt: skip
        seeded_init_all_(m, torch.Generator().manual_seed(seed))
        return m

    m = make(1)
    for name, p in m.named_parameters():
        if p.dim() == 2:
            bound = 1.0 / np.sqrt(p.shape[1])
            p = p.detach()
            assert float(p.abs().max()) <= bound
            assert float(p.abs().max()) > 0.9 * bound and float(p.mean().abs()) < 0.2 * bound
        elif name == "1.weight":
            assert torch.equal(p, torch.ones(40))
        else:
            assert torch.equal(p, torch.zeros_like(p)), name
    assert all(torch.equal(a, b) for a, b in zip(m.parameters(), make(1).parameters(), strict=True))
    assert not torch.equal(m[0].weight, make(2)[0].weight)


def test_actor_critic_parts_copy_the_targets_and_give_adam_the_learning_rate():
    gen = torch.Generator().manual_seed(0)
    nets = [torch.nn.Linear(4, 2) for _ in range(4)]
    for net in nets:
        seeded_init_all_(net, gen)
    actor, actor_t, critic, critic_t = nets
    opt_a, opt_c, networks = actor_critic_parts(actor, actor_t, critic, critic_t, 3e-4)
    assert [g["lr"] for g in (*opt_a.param_groups, *opt_c.param_groups)] == [3e-4, 3e-4]
    assert {id(p) for p in opt_a.param_groups[0]["params"]} == {id(p) for p in actor.parameters()}
    for online, target in ((actor, actor_t), (critic, critic_t)):
        pairs = zip(online.parameters(), target.parameters(), strict=True)
        assert all(torch.equal(a, b) for a, b in pairs)
        assert not any(p.requires_grad for p in target.parameters())
    assert networks == {"actor": actor, "actor_target": actor_t, "critic": critic,
                        "critic_target": critic_t}  # fmt: skip


@pytest.mark.parametrize("features", [True, False])
def test_baseline_step_clips_the_gradient_and_steps_the_feature_net_only_when_asked(
    monkeypatch, features
):
    """BaselineLearner.step_: the gradient of ``params`` is clipped to DQNConfig.grad_clip
    (global norm) before the optimizer steps, and the feature network's optimizer steps
    only with ``features`` (and train_cognition)."""
    learner, _ = filled_learner("ddpg", dqn_kw={"grad_clip": 0.05})
    params = list(learner.actor.parameters())
    stepped = []
    monkeypatch.setattr(learner.actor_opt, "step", lambda: stepped.append("actor"))
    monkeypatch.setattr(learner.feature_opt, "step", lambda: stepped.append("features"))
    jb = learner.buffer.sample_rows(*learner.buffer.draw(learner.rng, 3, 2))
    loss = 100.0 * sum((p**2).sum() for p in params)
    loss = loss + learner.features(jb.rows.bv, grad=True).pow(2).sum()
    learner.step_(loss, params, learner.actor_opt, features=features)
    norm = torch.sqrt(sum(p.grad.pow(2).sum() for p in params))
    assert float(norm) == pytest.approx(0.05, rel=1e-3)  # far above 0.05 before the clip
    assert stepped == (["actor", "features"] if features else ["actor"])


def test_buffer_frames_come_from_each_rows_own_episode_clamped_at_frame_0():
    """BaselineBuffer.frames (T3OMVP's history): each row's arrays at its own episode and
    frame, a frame before 0 read as frame 0, for a batch that mixes episodes."""
    learner, _ = filled_learner("t3omvp", episodes=2)
    buf = learner.buffer
    e0, e1 = sorted(buf._episodes)[:2]
    episode, frame = np.array([e0, e1, e0, e1, e1]), np.array([3, 2, -2, 0, -1])
    out = buf.frames(episode, frame)
    for k, (eid, f) in enumerate(zip(episode.tolist(), frame.tolist(), strict=True)):
        ep = buf._episodes[eid]
        for got, arr in zip(out, (ep.loc_p, ep.loc_e, ep.lane_p, ep.captured, ep.bv), strict=True):
            np.testing.assert_array_equal(got[k], arr[max(f, 0)])
    ep0, ep1 = buf._episodes[e0], buf._episodes[e1]
    assert not np.array_equal(ep0.loc_p[3], ep1.loc_p[2])  # the episodes are told apart
    assert not np.array_equal(ep1.loc_p[0], ep1.loc_p[1])  # and frame 0 from frame 1


@pytest.mark.parametrize("algo", ["dqn", "t3omvp"])  # per-pursuer files, shared files
def test_baseline_checkpoint_entries_name_their_files_and_load_back(algo, tmp_path):
    """save_checkpoint: one entry per file written (its agent name, the file's sha256,
    its path), each file's metadata naming its epoch and agent; load_checkpoint restores
    every network of another learner to these weights, and refuses a set whose pursuer
    files come from another epoch than its cognition file, naming both."""
    from pepcrl_tools.agents.checkpoint import CheckpointError, file_sha256, read_state_file

    learner, _ = filled_learner(algo)
    learner.update(0)
    entries = learner.save_checkpoint(tmp_path, 4)
    folder = tmp_path / "epoch_00004"
    assert sorted(p.name for p in folder.iterdir()) == sorted(e.path.name for e in entries)
    for agent, sha, path in entries:
        assert path.name == f"{agent}.ckpt" and sha == file_sha256(path)
        _, meta = read_state_file(path)
        assert (meta["epoch"], meta["agent"]) == (4, agent)
    want = {"cognition", *(["pursuer_0", "pursuer_1", "pursuer_2"] if algo == "dqn" else
                           ["agent", "mixer"])}  # fmt: skip
    assert {e.agent for e in entries} == want
    other, _ = filled_learner(algo, seed=9)
    key0 = next(iter(learner.networks))
    first = next(iter(learner.networks[key0].state_dict().values()))
    assert not torch.equal(first, next(iter(other.networks[key0].state_dict().values())))
    other.load_checkpoint(folder)
    for key, net in learner.networks.items():
        for (k, a), b in zip(net.state_dict().items(), other.networks[key].state_dict().values(),
                             strict=True):  # fmt: skip
            assert torch.equal(a, b), (key, k)
    if algo == "dqn":
        learner.save_checkpoint(tmp_path, 5)
        (tmp_path / "epoch_00005" / "pursuer_1.ckpt").replace(folder / "pursuer_1.ckpt")
        with pytest.raises(CheckpointError, match="pursuer_1.ckpt is from epoch 5, not 4"):
            other.load_checkpoint(folder)


@pytest.mark.parametrize("discount", ["step", "decision"])
def test_baseline_rows_sum_their_segments_rewards_under_the_configured_discount(discount):
    """A baseline's G: each row's reward, and every pursuer's joint reward beside it, is
    Σ_j γ^j r_(t0+j) over the row's steps under discount 'step' and the plain sum under
    'decision', from the episode's per-step rewards."""
    learner, _ = filled_learner("dqn", dqn_kw={"discount": discount, "gamma": 0.7})
    buf = learner.buffer
    pos, t = buf.draw(np.random.default_rng(1), 3, 40)
    jb = buf.sample_rows(pos, t)
    long = 0
    for i in range(len(jb.t0)):
        ep = buf._episodes[int(jb.episode[i])]
        t0, t1 = int(jb.t0[i]), int(jb.t1[i])
        w = 0.7 ** np.arange(t1 - t0) if discount == "step" else np.ones(t1 - t0)
        want = (w[:, None] * ep.rewards[t0:t1].astype(np.float64)).sum(0)
        np.testing.assert_allclose(jb.joint_reward[i], want, rtol=1e-5, atol=1e-5)
        agent = int(jb.rows.agent[i])
        assert jb.rows.reward[i] == pytest.approx(want[agent], rel=1e-5, abs=1e-5)
        long += t1 - t0 > 1 and bool(np.abs(ep.rewards[t0 + 1 : t1]).sum() > 0)
    assert long > 0  # rows whose later steps carry rewards: the weights are told apart


def test_epsilon_greedy_draws_once_per_pursuer_and_only_when_exploring():
    """epsilon_greedy: argmax Q; with ε > 0 and RNGs, pursuer n's turn is uniform when its
    own RNG's first draw is below ε (then one integer draw); ε = 0 draws nothing."""
    from pepcrl_tools.agents.baseline_policy import epsilon_greedy

    q = np.array([[0.0, 2.0, 1.0], [3.0, 0.0, 0.0], [0.0, 0.0, 5.0], [1.0, 4.0, 0.0],
                  [2.0, 1.0, 0.0]])  # fmt: skip
    rngs = [np.random.default_rng(s) for s in range(5)]
    acts, explored = epsilon_greedy(q, 0.0, rngs)
    assert acts.tolist() == [1, 0, 2, 1, 0] and explored.tolist() == [False] * 5
    fresh = [np.random.default_rng(s) for s in range(5)]
    assert [r.random() for r in rngs] == [r.random() for r in fresh]  # no draw at ε = 0
    acts, explored = epsilon_greedy(q, 0.5, [np.random.default_rng(s) for s in range(5)])
    for s in range(5):
        rng = np.random.default_rng(s)
        if rng.random() < 0.5:
            assert explored[s] and acts[s] == int(rng.integers(3))
        else:
            assert not explored[s] and acts[s] == q[s].argmax()
    assert 0 < explored.sum() < 5


def test_hard_gumbel_softmax_samples_the_softmax_and_passes_the_soft_gradient():
    """hard_gumbel_softmax: one-hot rows whose frequencies are softmax(logits) (20,000
    rows), whose values equal the hard sample and whose gradient is the soft sample's."""
    from pepcrl_tools.agents.baseline_policy import hard_gumbel_softmax

    # softmax (0.59, 0.36, 0.05); noise of the wrong sign gives (0.61, 0.37, 0.02)
    logits = torch.tensor([[0.5, 0.0, -2.0]]).repeat(20000, 1).requires_grad_(True)
    out = hard_gumbel_softmax(logits, torch.Generator().manual_seed(0))
    assert torch.equal(out.detach().sum(1), torch.ones(20000))
    assert set(out.detach().unique().tolist()) == {0.0, 1.0}
    freq = out.detach().mean(0)
    torch.testing.assert_close(freq, torch.softmax(logits[0].detach(), 0), atol=0.012, rtol=0)
    (out[:, 0]).sum().backward()
    assert logits.grad is not None and logits.grad.abs().sum() > 0


def test_run_episode_reports_its_steps_rewards_and_hooks(monkeypatch):
    """train.run_episode: the recorder sees every frame and the summary; the result holds
    the episode's arrays, its summary, each pursuer's reward summed over its steps and
    the step count; ε reaches the policy (ε = 1 explores every fresh turn)."""
    from pepcrl_tools.agents.train import NullRecorder, run_episode

    learner, env = filled_learner("dqn", episodes=0)

    class Rec(NullRecorder):
        def __init__(self) -> None:
            self.steps, self.summaries, self.explored = 0, [], 0

        def on_step(self, frame, decision) -> None:
            self.steps += 1
            self.explored += int(np.asarray(decision.explored).sum())

        def on_episode_end(self, summary) -> None:
            self.summaries.append(summary)

    rec = Rec()
    res = run_episode(env, learner.policy, seed=4, epsilon=1.0, rngs=learner.explore_rngs(0, 0),
                      recorder=rec)  # fmt: skip
    assert res.steps == res.arrays.n_steps == rec.steps - 1 > 1  # and the reset's frame
    assert rec.summaries == [res.summary]
    np.testing.assert_allclose(res.reward_sum, res.arrays.rewards.sum(0, dtype=np.float64))
    assert res.reward_sum.shape == (3,) and rec.explored > 0
    decision = learner.policy.act_per_agent(env.reset(2))
    assert decision.epsilon == 0.0 and decision.fresh.all()
