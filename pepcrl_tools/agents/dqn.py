"""DQN baseline: one independent Q-network per pursuer, uniform replay (Table III's DQN).

PEPCRL's path planner without its two contributions: no attention (each pursuer
targets its nearest uncaptured evader), no prioritization (uniform replay over the
pursuer's own junction transitions in G). Per pursuer n and gradient step:

    y = r·scale + γ (1 - terminated) max_a Q'_n(s', a)
    L_n = mean_b ½ (y - Q_n(s, a))²

Adam (``DQNConfig.lr``), per-agent gradient clipping, soft target update θ' <- τθ +
(1-τ)θ' after every step, ε-greedy acting. The N networks are stacked
(:class:`~pepcrl_tools.agents.networks.StackedQNet`) and run in one call, as PEPCRL's.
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
    epsilon_greedy,
)
from pepcrl_tools.agents.networks import StackedQNet, clip_stacked_, soft_update_, stacked_mlp

DEFAULTS: dict[str, Any] = {"lr": 1e-3, "tau": 0.01}
"""The PEPCRL family's departures from Table II (``recording.configs.FAMILY_DQN``: α 1e-3,
τ 0.01; γ 0.9 and batch 64 as Table II), since DQN is PEPCRL's planner without its two
contributions. At Table II's α 1e-4 and τ 0.001 it ended 40 and 80 grid3x3 epochs below
its own untrained network (README, "Baselines")."""


@dataclass(frozen=True, kw_only=True)
class Config(BaselineConfig):
    """DQN's own settings (the learning ones are :class:`DQNConfig`'s)."""


# ---------------------------------------------------------------------------- policy
class Policy(BaselinePolicy):
    def __init__(self, *, q_net: StackedQNet, **kw: Any) -> None:
        super().__init__(**kw)
        self.q_net = q_net
        self._layers: Any = None
        self._singles: list[torch.nn.Module] | None = None

    def _refresh(self) -> None:
        self._layers = None
        self._singles = None

    def _outputs(self, obs: Obs, epsilon: float, rngs: Sequence[np.random.Generator] | None):
        if self._layers is None:
            self._layers = self.q_net.frozen_layers()
        s = torch.from_numpy(obs.states)
        q = stacked_mlp(self._layers, s[:, None, :])[:, 0, :].numpy()
        actions, explored = epsilon_greedy(q, epsilon, rngs)
        return actions, q, None, q.max(axis=1), explored

    def _outputs_per_agent(self, obs: Obs):
        if self._singles is None:
            self._singles = [self.q_net.agent_module(n).requires_grad_(False)
                             for n in range(self.n_pursuers)]  # fmt: skip
        s = torch.from_numpy(obs.states)
        q = torch.stack([net(s[n : n + 1])[0] for n, net in enumerate(self._singles)]).numpy()
        return q.argmax(axis=1), q, None, q.max(axis=1), np.zeros(self.n_pursuers, bool)


# ---------------------------------------------------------------------------- learner
class Learner(BaselineLearner):
    def _build(self, gen: torch.Generator) -> None:
        dqn = self.spec.dqn
        self.q_net = StackedQNet(
            n_agents=self.n, in_dim=self.s_dim, hidden=dqn.hidden, generator=gen
        )
        self.q_target = StackedQNet(n_agents=self.n, in_dim=self.s_dim, hidden=dqn.hidden,
                                    generator=gen)  # fmt: skip
        self.q_target.load_state_dict(self.q_net.state_dict())
        self.q_target.requires_grad_(False)
        self.opt = torch.optim.Adam(self.q_net.parameters(), lr=dqn.lr)
        self.networks = {"online": self.q_net, "target": self.q_target}

    def _make_policy(self) -> Policy:
        return Policy(q_net=self.q_net, **self.policy_kwargs())

    def td_loss(self, jb: JointBatch, bsz: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(L (N,), δ (N, B)) on a batch whose row block n is pursuer n's."""
        n = self.n
        with torch.no_grad():
            s_next = self.own(self.states(jb, next_state=True, grad=False)["s"], jb)
            q_next = self.q_target(s_next.view(n, bsz, -1)).max(dim=2).values
            keep = self.discount(jb).view(n, bsz) * self.not_terminated(jb).view(n, bsz)
            y = self.rewards(jb).view(n, bsz) + keep * q_next
        s = self.own(self.states(jb, next_state=False, grad=True)["s"], jb)
        q = self.q_net(s.view(n, bsz, -1))
        q_sa = q.gather(2, torch.from_numpy(jb.rows.action).view(n, bsz, 1)).squeeze(2)
        delta = y - q_sa
        return (0.5 * delta.pow(2)).mean(dim=1), delta.detach()

    def gradient_step(self, jb: JointBatch, bsz: int) -> dict[str, np.ndarray]:
        loss_N, delta = self.td_loss(jb, bsz)
        self.opt.zero_grad(set_to_none=True)
        self.feature_opt.zero_grad(set_to_none=True)
        loss_N.sum().backward()
        if self.spec.dqn.grad_clip is not None:
            clip_stacked_(list(self.q_net.parameters()), self.n, self.spec.dqn.grad_clip)
        self.opt.step()
        if self.spec.cognition.train_cognition:
            if self.spec.dqn.grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(
                    self.feature_net.parameters(), self.spec.dqn.grad_clip
                )
            self.feature_opt.step()
        soft_update_(self.q_target, self.q_net, self.spec.dqn.tau)
        return {"critic": loss_N.detach().numpy(), "td_abs": delta.abs().mean(1).numpy()}
