"""TD3-DMAP baseline (de Souza et al., RA-L 2021), adapted to the three discrete turns.

The original is TD3 on continuous control with one policy trained on every pursuer's
experience, neighbours ordered by sweeping angle, an individual plus a group reward and
a curriculum. Here:

* one shared actor μ(s) (logits; its action is the probability vector π(s) =
  softmax μ(s)) and shared twin critics Q1, Q2(s, π) on the local state, all with
  targets;
* reward: the pursuer's own segment reward plus ``group_weight`` times the team's mean
  reward over the same steps (the group reward);
* critic target with target-policy smoothing on the probabilities and the clipped
  double-Q minimum:

      p̃ = normalise(clamp(π'(s') + clip(N(0, σ²), -c, c), ε, 1))
      y = r·scale + γ (1 - terminated) min(Q1'(s', p̃), Q2'(s', p̃))

* the actor (L = -mean Q1(s, π(s))) and the soft target updates (τ) only every
  ``policy_delay`` critic steps;
* curriculum: the capture distance of the training episodes falls linearly from
  ``curriculum_start`` (20 m) to the world's own d_min (5 m) over the first
  ``curriculum_fraction`` of the epochs (test and evaluation episodes keep d_min).

Neighbours by sweeping angle are not built: every baseline sees the same local state
[t, loc_n, loc_target, F] (issue 13). Acting samples a turn from π(s) (Gumbel-max) in
training episodes, argmax π(s) in greedy ones.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from pepcrl_tools.agents.baseline import (
    BaselineConfig,
    BaselineLearner,
    BaselinePolicy,
    JointBatch,
    Obs,
    actor_critic_parts,
    gumbel_max,
    softmax_np,
)
from pepcrl_tools.agents.networks import N_ACTIONS, StackedQNet, soft_update_, stacked_mlp
from pepcrl_tools.sim.config import ConfigError

DEFAULTS: dict[str, Any] = {"lr": 1e-3, "tau": 0.005}
"""TD3's own step size and τ (Fujimoto et al. 2018)."""


@dataclass(frozen=True, kw_only=True)
class Config(BaselineConfig):
    """TD3-DMAP's own settings."""

    policy_delay: int = 2
    """Critic steps per actor step (and per soft target update)."""
    target_noise: float = 0.2
    """σ of the Gaussian noise added to the target policy's probabilities."""
    noise_clip: float = 0.5
    """c: the noise is clipped to [-c, c]."""
    group_weight: float = 0.5
    """Weight of the group reward (the team's mean reward) added to a pursuer's own."""
    curriculum_start: float = 20.0
    """Capture distance (m) of the first epoch's training episodes."""
    curriculum_fraction: float = 0.5
    """Share of the epochs over which the distance falls to the world's d_min."""
    logit_l2: float = 1e-3
    """Weight of the mean squared actor logit added to the actor's loss, as MADDPG's (0:
    TD3's loss alone; the default until session 16). Without it the softmax of the
    deterministic actor saturated and the greedy policy froze on one turn: grid3x3 P8-E5
    always right, SR 0.00, its entropy 0 from epoch 12 (``experiments/action_shares.py``);
    at 1e-3 the same seed reached SR 0.48 (``experiments/td3_logit_l2.sh``)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.policy_delay < 1:
            raise ConfigError("td3-dmap: policy_delay must be >= 1")
        if not 0.0 <= self.curriculum_fraction <= 1.0:
            raise ConfigError("td3-dmap: curriculum_fraction must lie in [0, 1]")
        if self.logit_l2 < 0.0:
            raise ConfigError("td3-dmap: logit_l2 must be >= 0")


def clipped_double_q(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """min(Q1', Q2'): TD3's answer to the critic's overestimation."""
    return torch.minimum(q1, q2)


def smoothed_probs(
    probs_BA: torch.Tensor, sigma: float, clip: float, generator: torch.Generator
) -> torch.Tensor:
    """p̃ = normalise(clamp(p + clip(N(0, σ²), -c, c), 1e-6, 1)), noise from ``generator``."""
    noise = (torch.randn(probs_BA.shape, generator=generator) * sigma).clamp(-clip, clip)
    p = (probs_BA + noise).clamp(1e-6, 1.0)
    return p / p.sum(dim=-1, keepdim=True)


# ---------------------------------------------------------------------------- policy
class Policy(BaselinePolicy):
    def __init__(self, *, actor: StackedQNet, critic: StackedQNet, **kw: Any) -> None:
        super().__init__(**kw)
        self.actor, self.critic = actor, critic
        self._layers: Any = None
        self._singles: Any = None

    def _refresh(self) -> None:
        self._layers = None
        self._singles = None

    def _outputs(self, obs: Obs, epsilon: float, rngs: Sequence[np.random.Generator] | None):
        if self._layers is None:
            q1 = tuple((w[:1], b[:1]) for w, b in self.critic.frozen_layers())
            self._layers = (self.actor.frozen_layers(), q1)
        s = torch.from_numpy(obs.states)
        logits_t = stacked_mlp(self._layers[0], s[None])[0]
        probs = torch.softmax(logits_t, dim=1)
        x = torch.cat([s, probs], dim=1)[None]
        values = stacked_mlp(self._layers[1], x)[0, :, 0].numpy()
        q = self._pure_turns(s)  # Q1 of each pure turn
        lg = logits_t.numpy()
        greedy = lg.argmax(axis=1)
        actions = gumbel_max(lg, rngs) if rngs is not None else greedy
        return actions, q, softmax_np(lg), values, actions != greedy

    def _pure_turns(self, s_NS: torch.Tensor) -> np.ndarray:
        """(N, A): Q1(s_n, e_a) for each turn, one call of the shared critic."""
        n = s_NS.shape[0]
        eye = torch.eye(N_ACTIONS).expand(n, N_ACTIONS, N_ACTIONS)
        x = torch.cat([s_NS[:, None, :].expand(n, N_ACTIONS, -1), eye], 2).reshape(1, n * 3, -1)
        return stacked_mlp(self._layers[1], x)[0, :, 0].reshape(n, N_ACTIONS).numpy()

    def _outputs_per_agent(self, obs: Obs):
        n = self.n_pursuers
        if self._singles is None:
            self._singles = (self.actor.agent_module(0).requires_grad_(False),
                             self.critic.agent_module(0).requires_grad_(False))  # fmt: skip
        actor, q1 = self._singles
        s = torch.from_numpy(obs.states)
        eye = torch.eye(N_ACTIONS)
        lg, vals, qs = [], [], []
        for i in range(n):
            logits = actor(s[i : i + 1])
            p = torch.softmax(logits, dim=1)
            lg.append(logits[0])
            vals.append(q1(torch.cat([s[i : i + 1], p], 1))[0, 0])
            qs.append(q1(torch.cat([s[i : i + 1].expand(N_ACTIONS, -1), eye], 1))[:, 0])
        logits_np = torch.stack(lg).numpy()
        greedy = logits_np.argmax(axis=1)
        q = torch.stack(qs).numpy()
        return greedy, q, softmax_np(logits_np), torch.stack(vals).numpy(), np.zeros(n, bool)


# ---------------------------------------------------------------------------- learner
class Learner(BaselineLearner):
    shared_files = ("actor", "critic")

    def _build(self, gen: torch.Generator) -> None:
        h, s = self.spec.dqn.hidden, self.s_dim
        self.actor = StackedQNet(n_agents=1, in_dim=s, hidden=h, generator=gen)
        self.actor_target = StackedQNet(n_agents=1, in_dim=s, hidden=h, generator=gen)
        # the twin critics as two stacked networks: index 0 is Q1, 1 is Q2
        self.critic = StackedQNet(n_agents=2, in_dim=s + N_ACTIONS, hidden=h, n_actions=1,
                                  generator=gen)  # fmt: skip
        self.critic_target = StackedQNet(n_agents=2, in_dim=s + N_ACTIONS, hidden=h,
                                         n_actions=1, generator=gen)  # fmt: skip
        self.actor_opt, self.critic_opt, self.networks = actor_critic_parts(
            self.actor, self.actor_target, self.critic, self.critic_target, self.spec.dqn.lr
        )

    def _make_policy(self) -> Policy:
        return Policy(actor=self.actor, critic=self.critic, **self.policy_kwargs())

    def capture_distance(self, epoch: int, d_min: float) -> float:
        """The curriculum: the training episodes' capture distance at ``epoch``."""
        span = self.cfg.curriculum_fraction * self.spec.train.epochs
        if span <= 0.0:
            return d_min
        frac = min(1.0, epoch / span)
        return max(d_min, self.cfg.curriculum_start + frac * (d_min - self.cfg.curriculum_start))

    def mixed_reward(self, jb: JointBatch) -> torch.Tensor:
        """(B,): own reward + group_weight · the team's mean reward, scaled."""
        team = torch.from_numpy(jb.joint_reward).mean(dim=1)
        own = torch.from_numpy(jb.rows.reward)
        return (own + self.cfg.group_weight * team) * self.spec.dqn.reward_scale

    def td_target(self, jb: JointBatch) -> torch.Tensor:
        """(B,): y with target-policy smoothing and the clipped double-Q minimum."""
        with torch.no_grad():
            s2 = self.own(self.states(jb, next_state=True, grad=False)["s"], jb)
            p2 = torch.softmax(self.actor_target(s2[None])[0], dim=1)
            p2 = smoothed_probs(p2, self.cfg.target_noise, self.cfg.noise_clip, self.torch_gen)
            q2 = self.critic_target(torch.cat([s2, p2], 1)[None].expand(2, -1, -1))[..., 0]
            q_min = clipped_double_q(q2[0], q2[1])
            return self.mixed_reward(jb) + self.discount(jb) * self.not_terminated(jb) * q_min

    def gradient_step(self, jb: JointBatch, bsz: int) -> dict[str, np.ndarray]:
        """One critic step (and, every ``policy_delay``-th, the actor's and the targets');
        the rows are flat (``bsz`` per pursuer, unused here)."""
        n = self.n
        y = self.td_target(jb)
        s = self.own(self.states(jb, next_state=False, grad=True)["s"], jb)
        a = torch.nn.functional.one_hot(torch.from_numpy(jb.rows.action), N_ACTIONS).float()
        q = self.critic(torch.cat([s, a], 1)[None].expand(2, -1, -1))[..., 0]
        critic_rows = 0.5 * ((y - q[0]).pow(2) + (y - q[1]).pow(2))
        self.step_(critic_rows.mean(), list(self.critic.parameters()), self.critic_opt,
                   features=True)  # fmt: skip
        self.grad_steps += 1
        s_d = s.detach()
        logits = self.actor(s_d[None])[0]
        p = torch.softmax(logits, dim=1)
        actor_rows = torch.zeros(len(y))
        if self.grad_steps % self.cfg.policy_delay == 0:
            # Q1 only: the twin's stacked call, row block 0
            actor_rows = -self.critic(torch.cat([s_d, p], 1)[None].expand(2, -1, -1))[0, :, 0]
            if self.cfg.logit_l2 > 0.0:
                actor_rows = actor_rows + self.cfg.logit_l2 * logits.pow(2).mean(1)
            self.step_(actor_rows.mean(), list(self.actor.parameters()), self.actor_opt,
                       features=False)  # fmt: skip
            tau = self.spec.dqn.tau
            soft_update_(self.actor_target, self.actor, tau)
            soft_update_(self.critic_target, self.critic, tau)
        entropy = -(p.detach() * torch.log(p.detach() + 1e-12)).sum(1)

        def per_agent(x: torch.Tensor) -> np.ndarray:
            return x.detach().view(n, -1).mean(1).numpy()

        return {"critic": per_agent(critic_rows), "actor": per_agent(actor_rows),
                "entropy": per_agent(entropy), "td_abs": per_agent((y - q[0]).abs()),
                "q_min_target": per_agent(y)}  # fmt: skip
