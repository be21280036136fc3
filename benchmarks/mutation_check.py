"""Do the tests catch these bugs? Reapplies one-line mutations in turn, runs the tests
that should catch each, and prints whether they failed (killed) or passed (survived).
Each file is restored after each run, also on Ctrl-C.

Two sets:

* ``issue`` (the default): the five learning-maths bugs of issue 12 in
  ``pepcrl_tools/agents/pepcrl.py``, against the learning and agent tests;
* ``gaps``: mutmut survivors that session 8's run named as gaps in the tests
  (benchmarks/mutmut-agents-session8.md), reapplied by hand against the tests written
  for them in session 9: pepcrl's row offsets, discount and PN reward scale, its
  held lane decisions; the baselines' update record; PPO's sampling, ratio diagnostics
  and 'decision' discount; Gumbel-max and the NumPy softmax; T3OMVP's QMIX loss; the
  greedy interceptor case by case.

* ``gaps10``: 48 survivors of session 10's mutmut run over ``train``, ``baseline``,
  ``baseline_buffer`` and ``baseline_policy``, and of the config range checks
  (benchmarks/mutmut-gaps-session10.md), against the tests written for them
  (test_baseline_states, test_training_schedule, test_config_edges, two in test_agents
  and test_baselines).

    .venv/bin/python benchmarks/mutation_check.py [issue|gaps|gaps10|all]
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
AGENTS = "pepcrl_tools/agents/"
LEARNING = ("tests/test_learning_maths.py", "tests/test_agents.py")
BASELINES = ("tests/test_baselines.py", "tests/test_stochastic_acting.py")
GREEDY = ("tests/test_greedy_cases.py", "tests/test_heuristics.py")

# (name, file, line as it is, line mutated, tests)
Mutation = tuple[str, str, str, str, tuple[str, ...]]

ISSUE: list[Mutation] = [
    ("online network in the bootstrap", "pepcrl.py",
     "q_next_NBA = self.q_target(s_next", "q_next_NBA = self.q_net(s_next", LEARNING),
    ("IS weights dropped from the loss", "pepcrl.py",
     "(0.5 * weights_NB * delta_NB.pow(2))", "(0.5 * delta_NB.pow(2))", LEARNING),
    ("soft target update removed", "pepcrl.py",
     "soft_update_(self.q_target, self.q_net, self.spec.dqn.tau)", "pass", LEARNING),
    ("uniform draws instead of the PN's probabilities", "pepcrl.py",
     "replace=True, p=probs[n]", "replace=True, p=None", LEARNING),
    ("bootstrap sign flipped", "pepcrl.py",
     "y_NB = reward + disc * not_term", "y_NB = reward - disc * not_term", LEARNING),
]  # fmt: skip

GAPS: list[Mutation] = [
    ("one offset for every row of a step", "pepcrl.py",
     "np.floor(self.rng.random((n_agents, bsz)) * lengths[pick])",
     "np.floor(self.rng.random(None) * lengths[pick])", LEARNING),
    ("G summed without the per-step discount", "pepcrl.py",
     'step_gamma=spec.dqn.gamma if spec.dqn.discount == "step" else None,', "step_gamma=None,",
     LEARNING),
    ("PN rewards at the DQN's scale", "pepcrl.py",
     "reward_scale=spec.pn.reward_scale,", "reward_scale=spec.dqn.reward_scale,", LEARNING),
    ("exploration only above epsilon 1", "pepcrl_policy.py",
     "if epsilon > 0.0:", "if epsilon > 1.0:", LEARNING),
    ("explored flag never set", "pepcrl_policy.py",
     "                explored[n] = True", "                explored[n] = False", LEARNING),
    ("held turn for every pursuer", "pepcrl_policy.py",
     "actions = np.where(fresh, actions, self._held_action)",
     "actions = np.where(None, actions, self._held_action)", LEARNING),
    ("baseline record: epoch lost", "baseline.py",
     "epoch=epoch, algo=self.algo", "epoch=0, algo=self.algo", BASELINES),
    ("baseline record: chosen ids of the last step only", "baseline.py",
     "np.concatenate(chosen, axis=1), arrays, steps)", "chosen[-1], arrays, steps)",
     BASELINES),
    ("Gumbel noise sign", "baseline_policy.py",
     "g = -np.log(-np.log(", "g = np.log(-np.log(", BASELINES),
    ("softmax without the max shift", "baseline_policy.py",
     "e = np.exp(x_NA - x_NA.max(axis=1, keepdims=True))", "e = np.exp(x_NA)", BASELINES),
    ("PPO explored flag inverted", "ppo.py",
     "explored = actions != probs.argmax(axis=1)",
     "explored = actions == probs.argmax(axis=1)", BASELINES),
    ("PPO clip edge counted as clipped", "ppo.py",
     "return ((ratio - 1.0).abs() > clip)", "return ((ratio - 1.0).abs() >= clip)", BASELINES),
    ("PPO approx KL sign", "ppo.py",
     "(ratio - 1.0) - log_ratio", "(ratio - 1.0) + log_ratio", BASELINES),
    ("PPO figures swapped", "ppo.py",
     '"clip_fraction": clipped, "approx_kl": kl}', '"clip_fraction": kl, "approx_kl": clipped}',
     BASELINES),
    ("PPO decision discount squared", "ppo.py",
     'gamma = dqn.gamma if dqn.discount == "decision" else',
     'gamma = dqn.gamma ** 2 if dqn.discount == "decision" else', BASELINES),
    ("T3OMVP team reward summed", "t3omvp.py",
     "team = torch.from_numpy(jb.joint_reward).mean(1)",
     "team = torch.from_numpy(jb.joint_reward).sum(1)", BASELINES),
    ("T3OMVP bootstrap from the online agent", "t3omvp.py",
     "q2 = AgentMath(self.agent_target)", "q2 = AgentMath(self.agent)", BASELINES),
    ("T3OMVP table path: F's row taken from the first token", "t3omvp_frozen.py",
     "index_BNT.new_full((b, n, 1), k)", "index_BNT.new_full((b, n, 1), 0)", BASELINES),
    ("T3OMVP table path: frames' rows not offset", "t3omvp_frozen.py",
     "rows = (rows + (k + 1) * torch.arange(b)[:, None, None])",
     "rows = (rows + 0 * torch.arange(b)[:, None, None])", BASELINES),
    ("T3OMVP target copy one step early", "t3omvp.py",
     "if self.grad_steps % self.cfg.target_update_every == 0:",
     "if self.grad_steps % self.cfg.target_update_every == 1:", BASELINES),
    ("greedy queue per lane multiplied", "heuristics.py",
     "QUEUE_DELAY_S * per_edge / self._lane_count",
     "QUEUE_DELAY_S * per_edge * self._lane_count", GREEDY),
    ("greedy Dijkstra stops at a stale entry", "heuristics.py",
     "                continue\n            nd = d + float(w[x])",
     "                break\n            nd = d + float(w[x])", GREEDY),
    ("greedy cost: the rest of the edge divided", "heuristics.py",
     "/ self._edge_len[pe] * self._time[pe]\n            for j",
     "/ self._edge_len[pe] / self._time[pe]\n            for j", GREEDY),
    ("greedy cost: captured evader ends the row", "heuristics.py",
     "                    continue\n                g = int(goals[j])",
     "                    break\n                g = int(goals[j])", GREEDY),
    ("greedy head-on ahead of the evader", "heuristics.py",
     "self._edge_len[g] - float(frame.evader_pos[j])",
     "self._edge_len[g] + float(frame.evader_pos[j])", GREEDY),
    ("greedy one-way rule", "heuristics.py",
     "if pe == g and (g == e_edge[j] or pos <= ahead):",
     "if pe == g and (g == e_edge[j] and pos <= ahead):", GREEDY),
    ("greedy turn: edge 0 skipped", "heuristics.py",
     "            if x < 0:\n                continue",
     "            if x <= 0:\n                continue", GREEDY),
    ("greedy turn: ties to the last", "heuristics.py",
     "if c < best_cost - 1e-9:", "if c < best_cost + 1e-9:", GREEDY),
    ("greedy: evader 0's pursuers unsteered", "heuristics.py",
     "            if t >= 0:\n                actions[i]",
     "            if t > 0:\n                actions[i]", GREEDY),
    ("greedy spread from four pursuers", "heuristics.py",
     "if len(mine) < 3 or g0 == ev:", "if len(mine) <= 3 or g0 == ev:", GREEDY),
    ("greedy spread: pursuer position added", "heuristics.py",
     "rest = max(0.0, self._edge_len[pe] - float(frame.pursuer_pos[i]))",
     "rest = max(0.0, self._edge_len[pe] + float(frame.pursuer_pos[i]))", GREEDY),
    ("greedy spread: on its exit, stays there", "heuristics.py",
     "dest[i] = g0 if int(p_edge[i]) == c else c", "dest[i] = c", GREEDY),
]  # fmt: skip

STATES = ("tests/test_baseline_states.py",)
SCHEDULE = ("tests/test_training_schedule.py",)
CONFIG = ("tests/test_config_edges.py",)
TRAIN = ("tests/test_agents.py::test_algorithm_2_r_n_is_the_epochs_per_step_reward_and_delta_r_its_rise",)  # noqa: E501
# session 10: mutmut survivors in baseline and baseline_policy (benchmarks/mutmut-gaps-session10.md)
GAPS10: list[Mutation] = [
    ("acting state: target loc from a pursuer's row", "baseline_policy.py",
     "loc_t = loc[n + np.maximum(tgt, 0)]", "loc_t = loc[n - np.maximum(tgt, 0)]", STATES),
    ("acting state: evader 0's loc dropped", "baseline_policy.py",
     "loc_t = loc[n + np.maximum(tgt, 0)] * (tgt >= 0)",
     "loc_t = loc[n + np.maximum(tgt, 0)] * (tgt > 0)", STATES),
    ("acting state: t times the time scale", "baseline_policy.py",
     "parts = [np.full((n, 1), t / self.time_scale, np.float32)",
     "parts = [np.full((n, 1), t * self.time_scale, np.float32)", STATES),
    ("acting global state: t times the time scale", "baseline_policy.py",
     "[self.t / time_scale],", "[self.t * time_scale],", STATES),
    ("torch state: evader 0's loc dropped", "baseline_policy.py",
     "loc_t_BNd * (targets_BN >= 0)", "loc_t_BNd * (targets_BN > 0)", STATES),
    ("torch state: no-target rows take evader 1", "baseline_policy.py",
     "safe_BN = targets_BN.clamp(min=0)", "safe_BN = targets_BN.clamp(min=1)", STATES),
    ("LayerNorm weights initialised to 2", "baseline.py", "p.fill_(1.0)", "p.fill_(2.0)", STATES),
    ("actor's Adam at its default lr", "baseline.py",
     "torch.optim.Adam(actor.parameters(), lr=lr)", "torch.optim.Adam(actor.parameters())", STATES),
    ("actor-critic targets take gradients", "baseline.py",
     "target.requires_grad_(False)\n    networks",
     "target.requires_grad_(True)\n    networks", STATES),
    ("baseline step never clips", "baseline.py",
     "clip = self.spec.dqn.grad_clip\n        if clip is not None:\n            clip_stacked_",
     "clip = None\n        if clip is not None:\n            clip_stacked_", STATES),
    ("Algorithm 2: r_n times the steps", "train.py",
     "r_n = reward_sum / max(1, steps)", "r_n = reward_sum * max(1, steps)", TRAIN),
    ("Algorithm 2: r_n from the last episode only", "train.py",
     "reward_sum += ep.rewards.sum(axis=0, dtype=np.float64)",
     "reward_sum = ep.rewards.sum(axis=0, dtype=np.float64)", TRAIN),
    ("Algorithm 2: steps of the last episode only", "train.py",
     "steps += ep.n_steps", "steps = ep.n_steps", TRAIN),
    ("training: test episodes explore, training ones do not", "train.py",
     'explore = kind == "train"', 'explore = kind != "train"', SCHEDULE),
    ("training: no episode explores", "train.py",
     "epsilon=eps if explore else 0.0,", "epsilon=eps if explore and False else 0.0,", SCHEDULE),
    ("training: tests one epoch early", "train.py",
     "testing = tc.eval_every > 0 and (epoch + 1) % tc.eval_every == 0",
     "testing = tc.eval_every > 0 and (epoch - 1) % tc.eval_every == 0", SCHEDULE),
    ("training: checkpoints two epochs early", "train.py",
     "every = tc.checkpoint_every > 0 and (epoch + 1) % tc.checkpoint_every == 0",
     "every = tc.checkpoint_every > 0 and (epoch - 1) % tc.checkpoint_every == 0", SCHEDULE),
    ("training: episode numbers restart each epoch", "train.py",
     "episode_counter += len(metas)", "episode_counter = len(metas)", SCHEDULE),
    ("training: tests at the curriculum's distance", "train.py",
     "capture_distance=d_train if explore else None,",
     "capture_distance=d_train if explore or True else None,", SCHEDULE),
    ("training: curriculum at epoch 0 throughout", "train.py",
     "return float(schedule(epoch, config.capture_distance))",
     "return float(schedule(0, config.capture_distance))", SCHEDULE),
    ("history frames: every row from the last episode", "baseline_buffer.py",
     "sel = np.flatnonzero(episode == eid)", "sel = None", STATES),
    ("history frames clamped at frame 1", "baseline_buffer.py",
     "frame = np.maximum(np.asarray(frame, np.int64), 0)",
     "frame = np.maximum(np.asarray(frame, np.int64), 1)", STATES),
    ("checkpoint entry without its agent name", "baseline.py",
     "entries.append(CheckpointEntry(name, sha, path))",
     "entries.append(CheckpointEntry(None, sha, path))", STATES),
    ("shared checkpoint file's metadata without its name", "baseline.py",
     "fname, write_state_file(path, tensors, self._meta(epoch, fname)), path",
     "fname, write_state_file(path, tensors, self._meta(epoch, None)), path", STATES),
    ("update record: β 1 for a learner without a PN", "baseline.py",
     "epoch=epoch, algo=self.algo, beta=0.0,", "epoch=epoch, algo=self.algo, beta=1.0,",
     BASELINES),
    ("update record: no IS weights", "baseline.py",
     "probabilities=probs, is_weights=np.ones((self.n, g)),",
     "probabilities=probs, is_weights=None,", BASELINES),
    ("baseline G discounts per step under 'decision'", "baseline.py",
     'step_gamma=spec.dqn.gamma if spec.dqn.discount == "step" else None,',
     'step_gamma=spec.dqn.gamma if spec.dqn.discount == "step" or True else None,', STATES),
    ("epsilon-greedy: explored flags sized by the turns", "baseline_policy.py",
     "explored = np.zeros(q_NA.shape[0], dtype=bool)",
     "explored = np.zeros(q_NA.shape[1], dtype=bool)", STATES),
    ("epsilon-greedy draws at epsilon 0", "baseline_policy.py",
     "if epsilon > 0.0 and rngs is not None:", "if epsilon >= 0.0 and rngs is not None:",
     STATES),
    ("Gumbel-softmax noise added with its sign flipped", "baseline_policy.py",
     "soft = torch.softmax(logits_BA - torch.log(-torch.log(u)), dim=-1)",
     "soft = torch.softmax(logits_BA + torch.log(-torch.log(u)), dim=-1)", STATES),
    ("run_episode: reward summed over the pursuers", "train.py",
     "reward_sum = arrays.rewards.sum(axis=0, dtype=np.float64)",
     "reward_sum = arrays.rewards.sum(axis=None, dtype=np.float64)", STATES),
    ("run_episode: the recorder misses the steps", "train.py",
     "arrays, summary = play(env, policy, job, on_step=rec.on_step)",
     "arrays, summary = play(env, policy, job, on_step=None)", STATES),
    ("run_episode: epsilon dropped", "train.py",
     "job = RolloutJob(seed=seed, epsilon=epsilon, rngs=None if rngs is None else tuple(rngs))",
     "job = RolloutJob(seed=seed, rngs=None if rngs is None else tuple(rngs))", STATES),
    ("per-agent decision logged at epsilon 1", "baseline_policy.py",
     "return self._decision(obs, *self._outputs_per_agent(obs), 0.0)",
     "return self._decision(obs, *self._outputs_per_agent(obs), 1.0)", STATES),
    # the config range checks at their edges (session 9's named gap), tests/test_config_edges.py
    ("DQN gamma 1 accepted", "config.py",
     "if not 0.0 <= self.gamma < 1.0:", "if not 0.0 <= self.gamma <= 1.0:", CONFIG),
    ("DQN gamma 0 refused", "config.py",
     "if not 0.0 <= self.gamma < 1.0:", "if not 0.0 < self.gamma < 1.0:", CONFIG),
    ("DQN tau 1 refused", "config.py",
     "if not 0.0 < self.tau <= 1.0:", "if not 0.0 < self.tau < 1.0:", CONFIG),
    ("PN beta0 0 accepted", "config.py",
     "if not 0.0 < self.beta0 <= 1.0:", "if not 0.0 <= self.beta0 <= 1.0:", CONFIG),
    ("cognition widths refused only together", "config.py",
     "if self.n_heads < 1 or self.key_dim < 1 or self.feature_dim < 1:",
     "if self.n_heads < 1 and self.key_dim < 1 or self.feature_dim < 1:", CONFIG),
    ("PN k refused only with the personal set", "config.py",
     "if self.k < 1 or self.personal_set_size < 1:",
     "if self.k < 1 and self.personal_set_size < 1:", CONFIG),
    ("learn_start at max_cap refused", "config.py",
     "if not 0 <= self.learn_start <= self.max_cap:",
     "if not 0 <= self.learn_start < self.max_cap:", CONFIG),
    ("max_cap 1 refused", "config.py", "if self.max_cap < 1:", "if self.max_cap <= 1:", CONFIG),
    ("PN zeta 0 accepted", "config.py", "if self.zeta <= 0.0:", "if self.zeta < 0.0:", CONFIG),
    ("DQN reward_scale 0 accepted", "config.py",
     "if self.reward_scale <= 0.0:", "if self.reward_scale < 0.0:", CONFIG),
    ("time_scale 0 accepted", "baseline.py",
     "if self.time_scale <= 0.0:", "if self.time_scale < 0.0:", CONFIG),
    ("time_scale below 1 refused", "baseline.py",
     "if self.time_scale <= 0.0:", "if self.time_scale <= 1.0:", CONFIG),
    ("epochs refused only with episodes_per_epoch", "config.py",
     "if self.epochs < 1 or self.episodes_per_epoch < 1:",
     "if self.epochs < 1 and self.episodes_per_epoch < 1:", CONFIG),
    ("feature net stepped without features", "baseline.py",
     "if features and self.spec.cognition.train_cognition:",
     "if features or self.spec.cognition.train_cognition:", STATES),
]  # fmt: skip

SETS = {"issue": ISSUE, "gaps": GAPS, "gaps10": GAPS10, "all": ISSUE + GAPS + GAPS10}


def check(mutations: list[Mutation]) -> int:
    """Runs each mutation; returns how many survived (or could not be applied)."""
    survived = 0
    for name, file, old, new, tests in mutations:
        target = ROOT / AGENTS / file
        original = target.read_text()
        if original.count(old) != 1:
            print(f"{name}: the line to mutate is not found once in {file} (code changed?)")
            survived += 1
            continue
        try:
            target.write_text(original.replace(old, new))
            proc = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests],
                cwd=ROOT,
                capture_output=True,
                text=True,
            )
        finally:
            target.write_text(original)
        killed = proc.returncode != 0
        survived += not killed
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("FAILED")]
        print(f"{'killed  ' if killed else 'SURVIVED'} {name}: {lines[0] if lines else ''}")
    return survived


def main() -> int:
    which = sys.argv[1] if len(sys.argv) > 1 else "issue"
    if which not in SETS:
        print(f"unknown set {which!r}; known: {', '.join(SETS)}")
        return 2
    mutations = SETS[which]
    survived = check(mutations)
    print(f"{len(mutations) - survived} of {len(mutations)} mutations killed")
    return 1 if survived else 0


if __name__ == "__main__":
    raise SystemExit(main())
