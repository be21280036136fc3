"""MADDPG baseline (discrete, the usual form): a shared Gumbel actor, centralised critics.

One actor μ(s^n) is shared by every pursuer (local state in, logits over the turns out);
each pursuer n has its own centralised critic Q_n(g, a_1..a_N) on the global state g and
the joint one-hot actions. Decisions are asynchronous (each pursuer reaches its junctions
at its own times), so a transition is one pursuer's junction segment [t0, t1): its
critic sees g(t0) and the turns every pursuer had chosen on frame t0, and its target
the team at t1:

    y   = r_n·scale + γ (1 - terminated) Q'_n(g(t1), one-hot(argmax μ'(s^m(t1))) for all m)
    L_Q = mean ½ (y - Q_n(g(t0), one-hot a_1(t0) .. a_N(t0)))²
    L_μ = -mean Q_n(g(t0), .., ĥ_n, ..) + 1e-3 mean(logits²)

with ĥ_n a hard Gumbel-softmax sample of μ(s^n(t0)) in place of pursuer n's own turn (the
others' stay as logged). τ 0.01, minibatch 32, lr 1e-3.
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
    hard_gumbel_softmax,
    softmax_np,
)
from pepcrl_tools.agents.ddpg import one_hot
from pepcrl_tools.agents.networks import N_ACTIONS, StackedQNet, soft_update_, stacked_mlp

DEFAULTS: dict[str, Any] = {"lr": 1e-3, "tau": 0.01, "batch_size": 32}
"""Issue 13: τ 0.01, minibatch 32 (lr 1e-3 as DDPG's)."""


@dataclass(frozen=True, kw_only=True)
class Config(BaselineConfig):
    """MADDPG's own settings."""

    logit_l2: float = 1e-3
    """Weight of the L2 penalty on the actor's logits in the actor loss."""


def critic_input(g_BG: torch.Tensor, joint_BNA: torch.Tensor) -> torch.Tensor:
    """(B, G + N·A): [g, one-hot a_1, .., one-hot a_N]."""
    return torch.cat([g_BG, joint_BNA.reshape(g_BG.shape[0], -1)], dim=1)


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

    def _joint_inputs(self, obs: Obs, greedy: np.ndarray) -> torch.Tensor:
        """(N, A, G + N·A): for critic n and turn a, g with every pursuer on its greedy
        turn except pursuer n on a."""
        n = self.n_pursuers
        g = torch.from_numpy(obs.global_state(n, self.time_scale))
        joint = np.broadcast_to(np.eye(N_ACTIONS, dtype=np.float32)[greedy], (n, N_ACTIONS, n, 3))
        joint = joint.copy()
        joint[np.arange(n), :, np.arange(n), :] = np.eye(N_ACTIONS, dtype=np.float32)
        x = torch.from_numpy(joint.reshape(n, N_ACTIONS, -1))
        return torch.cat([g.expand(n, N_ACTIONS, -1), x], dim=2)

    def _outputs(self, obs: Obs, epsilon: float, rngs: Sequence[np.random.Generator] | None):
        if self._layers is None:
            self._layers = (self.actor.frozen_layers(), self.critic.frozen_layers())
        s = torch.from_numpy(obs.states)[None]
        logits = stacked_mlp(self._layers[0], s)[0].numpy()
        greedy = logits.argmax(axis=1)
        q = stacked_mlp(self._layers[1], self._joint_inputs(obs, greedy))[..., 0].numpy()
        actions = gumbel_max(logits, rngs) if rngs is not None else greedy
        values = q[np.arange(self.n_pursuers), greedy]
        return actions, q, softmax_np(logits), values, actions != greedy

    def _outputs_per_agent(self, obs: Obs):
        n = self.n_pursuers
        if self._singles is None:
            self._singles = (self.actor.agent_module(0).requires_grad_(False),
                             [self.critic.agent_module(i).requires_grad_(False)
                              for i in range(n)])  # fmt: skip
        actor, critics = self._singles
        s = torch.from_numpy(obs.states)
        lg = torch.stack([actor(s[i : i + 1])[0] for i in range(n)]).numpy()
        greedy = lg.argmax(axis=1)
        x = self._joint_inputs(obs, greedy)
        q = torch.stack([critics[i](x[i])[:, 0] for i in range(n)]).numpy()
        return greedy, q, softmax_np(lg), q[np.arange(n), greedy], np.zeros(n, bool)


# ---------------------------------------------------------------------------- learner
class Learner(BaselineLearner):
    shared_files = ("actor",)

    def _build(self, gen: torch.Generator) -> None:
        h, n = self.spec.dqn.hidden, self.n
        c_in = self.g_dim + n * N_ACTIONS
        self.actor = StackedQNet(n_agents=1, in_dim=self.s_dim, hidden=h, generator=gen)
        self.actor_target = StackedQNet(n_agents=1, in_dim=self.s_dim, hidden=h, generator=gen)
        self.critic = StackedQNet(n_agents=n, in_dim=c_in, hidden=h, n_actions=1, generator=gen)
        self.critic_target = StackedQNet(n_agents=n, in_dim=c_in, hidden=h, n_actions=1,
                                         generator=gen)  # fmt: skip
        self.actor_opt, self.critic_opt, self.networks = actor_critic_parts(
            self.actor, self.actor_target, self.critic, self.critic_target, self.spec.dqn.lr
        )

    def _make_policy(self) -> Policy:
        return Policy(actor=self.actor, critic=self.critic, **self.policy_kwargs())

    def critic_inputs(self, jb: JointBatch, *, grad: bool) -> tuple[torch.Tensor, dict]:
        """((B, G + N·A) the critic's input at t0 with the logged joint turns, the t0 views)."""
        now = self.states(jb, next_state=False, grad=grad)
        return critic_input(now["g"], one_hot(torch.from_numpy(jb.joint_action))), now

    def td_target(self, jb: JointBatch, bsz: int) -> torch.Tensor:
        """(N, B): y with every pursuer's next turn from the target actor's argmax."""
        n = self.n
        with torch.no_grad():
            nxt = self.states(jb, next_state=True, grad=False)
            b = nxt["s"].shape[0]
            a2 = one_hot(self.actor_target(nxt["s"].reshape(1, b * n, -1))[0].argmax(1))
            x2 = critic_input(nxt["g"], a2.view(b, n, N_ACTIONS))
            q2 = self.critic_target(x2.view(n, bsz, -1))[..., 0]
            r = self.rewards(jb).view(n, bsz)
            return r + self.discount(jb).view(n, bsz) * self.not_terminated(jb).view(n, bsz) * q2

    def gradient_step(self, jb: JointBatch, bsz: int) -> dict[str, np.ndarray]:
        n = self.n
        y = self.td_target(jb, bsz)
        x, now = self.critic_inputs(jb, grad=True)
        q = self.critic(x.view(n, bsz, -1))[..., 0]
        critic_N = (0.5 * (y - q).pow(2)).mean(1)
        self.step_(critic_N.sum(), list(self.critic.parameters()), self.critic_opt,
                   features=True, stacked=n)  # fmt: skip
        # actor: pursuer n's own turn replaced by a Gumbel sample of μ(s^n)
        s_own = self.own(now["s"], jb).detach()
        logits = self.actor(s_own[None])[0]
        sample = hard_gumbel_softmax(logits, self.torch_gen)
        joint = one_hot(torch.from_numpy(jb.joint_action))
        mask = torch.nn.functional.one_hot(torch.from_numpy(jb.rows.agent), n).to(torch.float32)
        joint = joint * (1.0 - mask[..., None]) + sample[:, None, :] * mask[..., None]
        x_a = critic_input(now["g"].detach(), joint)
        actor_rows = -self.critic(x_a.view(n, bsz, -1))[..., 0]
        l2 = logits.pow(2).mean(1).view(n, bsz)
        actor_N = (actor_rows + self.cfg.logit_l2 * l2).mean(1)
        self.step_(actor_N.sum() / n, list(self.actor.parameters()), self.actor_opt,
                   features=False)  # fmt: skip
        tau = self.spec.dqn.tau
        soft_update_(self.actor_target, self.actor, tau)
        soft_update_(self.critic_target, self.critic, tau)
        p = torch.softmax(logits.detach(), dim=1)
        entropy_N = -(p * torch.log(p + 1e-12)).sum(1).view(n, bsz).mean(1)
        td_abs = (y - q).abs().mean(1).detach().numpy()
        return {"critic": critic_N.detach().numpy(), "actor": actor_N.detach().numpy(),
                "entropy": entropy_N.numpy(), "td_abs": td_abs}  # fmt: skip
