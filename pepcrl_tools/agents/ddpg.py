"""DDPG baseline: per-pursuer actor with a hard Gumbel-softmax output, local critic.

Each pursuer n has its own actor μ_n(s) (logits over the three turns) and critic
Q_n(s, one-hot a), with target copies. Per gradient step, on pursuer n's rows:

    critic:  y = r·scale + γ (1 - terminated) Q'_n(s', one-hot(argmax μ'_n(s')))
             L_Q = mean ½ (y - Q_n(s, one-hot a))²
    actor:   L_μ = -mean Q_n(s, ĥ),  ĥ = hard Gumbel-softmax sample of μ_n(s)
             (one-hot forward, the soft sample's gradient: straight-through)

then θ' <- τθ + (1-τ)θ' for both targets (lr 1e-3, τ 0.01). Acting draws a hard
Gumbel-softmax sample (the Gumbel-max trick) in training episodes and takes argmax μ(s)
in greedy ones. F trains through the critic loss.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from pepcrl_tools.agents.baseline import (
    BaselineConfig,
    BaselineLearner,
    BaselinePolicy,
    JointBatch,
    Obs,
    actor_critic_parts,
    gumbel_max,
    hard_gumbel_softmax,
    softmax_np,
)
from pepcrl_tools.agents.networks import N_ACTIONS, StackedQNet, soft_update_, stacked_mlp

DEFAULTS: dict[str, Any] = {"lr": 1e-3, "tau": 0.01}
"""Issue 13: lr 1e-3, τ 0.01."""


@dataclass(frozen=True, kw_only=True)
class Config(BaselineConfig):
    """DDPG's own settings."""

    logit_l2: float = 0.0
    """Weight of an L2 penalty on the actor's logits (MADDPG uses 1e-3)."""


def one_hot(a: torch.Tensor) -> torch.Tensor:
    return nn.functional.one_hot(a, N_ACTIONS).to(torch.float32)


def all_actions_q(layers: Any, s_NS: torch.Tensor) -> torch.Tensor:
    """(N, A): Q_n(s_n, e_a) for every turn a, one stacked call."""
    n = s_NS.shape[0]
    eye = torch.eye(N_ACTIONS).expand(n, N_ACTIONS, N_ACTIONS)
    x = torch.cat([s_NS[:, None, :].expand(n, N_ACTIONS, -1), eye], dim=2)
    return stacked_mlp(layers, x)[..., 0]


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
            self._layers = (self.actor.frozen_layers(), self.critic.frozen_layers())
        s = torch.from_numpy(obs.states)
        logits = stacked_mlp(self._layers[0], s[:, None, :])[:, 0, :].numpy()
        q = all_actions_q(self._layers[1], s).numpy()
        greedy = logits.argmax(axis=1)
        actions = gumbel_max(logits, rngs) if rngs is not None else greedy
        values = q[np.arange(self.n_pursuers), greedy]
        return actions, q, softmax_np(logits), values, actions != greedy

    def _outputs_per_agent(self, obs: Obs):
        n = self.n_pursuers
        if self._singles is None:
            self._singles = [(self.actor.agent_module(i).requires_grad_(False),
                              self.critic.agent_module(i).requires_grad_(False))
                             for i in range(n)]  # fmt: skip
        s = torch.from_numpy(obs.states)
        eye = torch.eye(N_ACTIONS)
        logits = torch.stack([a(s[i : i + 1])[0] for i, (a, _) in enumerate(self._singles)])
        q = torch.stack([c(torch.cat([s[i : i + 1].expand(N_ACTIONS, -1), eye], 1))[:, 0]
                         for i, (_, c) in enumerate(self._singles)]).numpy()  # fmt: skip
        lg = logits.numpy()
        greedy = lg.argmax(axis=1)
        return greedy, q, softmax_np(lg), q[np.arange(n), greedy], np.zeros(n, bool)


# ---------------------------------------------------------------------------- learner
class Learner(BaselineLearner):
    def _build(self, gen: torch.Generator) -> None:
        h, n, s = self.spec.dqn.hidden, self.n, self.s_dim

        def stacked(in_dim: int, out: int) -> StackedQNet:
            return StackedQNet(n_agents=n, in_dim=in_dim, hidden=h, n_actions=out, generator=gen)

        self.actor, self.actor_target = stacked(s, N_ACTIONS), stacked(s, N_ACTIONS)
        self.critic, self.critic_target = stacked(s + N_ACTIONS, 1), stacked(s + N_ACTIONS, 1)
        self.actor_opt, self.critic_opt, self.networks = actor_critic_parts(
            self.actor, self.actor_target, self.critic, self.critic_target, self.spec.dqn.lr
        )

    def _make_policy(self) -> Policy:
        return Policy(actor=self.actor, critic=self.critic, **self.policy_kwargs())

    def td_target(self, jb: JointBatch, bsz: int) -> torch.Tensor:
        """(N, B): y = r·scale + γ (1 - terminated) Q'_n(s', one-hot(argmax μ'_n(s')))."""
        n = self.n
        with torch.no_grad():
            s2 = self.own(self.states(jb, next_state=True, grad=False)["s"], jb).view(n, bsz, -1)
            a2 = one_hot(self.actor_target(s2).argmax(dim=2))
            q2 = self.critic_target(torch.cat([s2, a2], dim=2))[..., 0]
            r = self.rewards(jb).view(n, bsz)
            return r + self.discount(jb).view(n, bsz) * self.not_terminated(jb).view(n, bsz) * q2

    def gradient_step(self, jb: JointBatch, bsz: int) -> dict[str, np.ndarray]:
        n = self.n
        y = self.td_target(jb, bsz)
        s = self.own(self.states(jb, next_state=False, grad=True)["s"], jb).view(n, bsz, -1)
        a = one_hot(torch.from_numpy(jb.rows.action).view(n, bsz))
        q = self.critic(torch.cat([s, a], dim=2))[..., 0]
        critic_N = (0.5 * (y - q).pow(2)).mean(1)
        self.step_(critic_N.sum(), list(self.critic.parameters()), self.critic_opt,
                   features=True, stacked=n)  # fmt: skip
        s_d = s.detach()
        logits = self.actor(s_d)
        sample = hard_gumbel_softmax(logits, self.torch_gen)
        actor_N = -self.critic(torch.cat([s_d, sample], dim=2))[..., 0].mean(1)
        if self.cfg.logit_l2 > 0.0:
            actor_N = actor_N + self.cfg.logit_l2 * logits.pow(2).mean(dim=(1, 2))
        self.step_(actor_N.sum(), list(self.actor.parameters()), self.actor_opt,
                   features=False, stacked=n)  # fmt: skip
        tau = self.spec.dqn.tau
        soft_update_(self.actor_target, self.actor, tau)
        soft_update_(self.critic_target, self.critic, tau)
        p = torch.softmax(logits.detach(), dim=2)
        entropy_N = -(p * torch.log(p + 1e-12)).sum(2).mean(1)
        td_abs = (y - q).abs().mean(1).detach().numpy()
        return {"critic": critic_N.detach().numpy(), "actor": actor_N.detach().numpy(),
                "entropy": entropy_N.numpy(), "td_abs": td_abs}  # fmt: skip
