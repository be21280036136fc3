"""PPO baseline: one actor-critic shared by every pursuer, clipped surrogate, GAE.

On-policy: G holds exactly the episodes of the last epoch (capacity N x
episodes_per_epoch whatever ``max_cap`` says), all collected with the current weights.
Each update (Algorithm 2's begin_epoch, when G is full):

1. per transition k of each pursuer's experience, in time order, with V the critic:
   δ_k = r_k·scale + γ (1 - terminated_k) V(s'_k) - V(s_k) and
   A_k = δ_k + γλ (1 - terminated_k) A_{k+1} (A after an experience's last transition
   is 0; a truncated last transition still bootstraps on V(s')); returns R_k = A_k + V(s_k);
2. ``update_epochs`` passes over G in ``minibatches`` shuffled minibatches of
   L = mean[max(-A ρ, -A clip(ρ, 1-ε, 1+ε))] + c_v mean[½ (V(s) - R)²] - c_e mean[H(π(s))]
   with ρ = π(a|s) / π_old(a|s) (advantages normalised per minibatch);
3. **G is cleared**: no transition is used by two updates (the lab's own PPO kept its
   buffer, which made it off-policy without correction).

γ is Table II's 0.9 per junction decision. Acting samples a ~ π(s) in the training
episodes and takes argmax π(s) in the greedy ones. F (the traffic feature) is trained
through the value loss only.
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
    BaselineUpdateRecord,
    Obs,
    softmax_np,
)
from pepcrl_tools.agents.networks import StackedQNet, stacked_mlp
from pepcrl_tools.sim.config import ConfigError

DEFAULTS: dict[str, Any] = {"lr": 1e-3}
"""Adam 1e-3 (the paper gives none). With the usual 3e-4 and 4 passes per update, 80
epochs on grid3x3 P6-E3 ended below random (AR 6.49, SR 0.10: a nearly state-blind
policy whose argmax was always the same turn); 1e-3 with 10 passes reached AR 20.96,
SR 0.88 (experiments/session_queue.sh, fixes())."""


@dataclass(frozen=True, kw_only=True)
class Config(BaselineConfig):
    """PPO's own settings (issue 13: λ 0.95, clip 0.2, entropy 0.01)."""

    gae_lambda: float = 0.95
    """λ of the generalised advantage estimate."""
    clip: float = 0.2
    """ε of the clipped surrogate."""
    ent_coef: float = 0.01
    """c_e: weight of the entropy bonus."""
    vf_coef: float = 0.5
    """c_v: weight of the value loss."""
    update_epochs: int = 10
    """Passes over G per update (10, as Stable-Baselines3's PPO; G holds only the last
    epoch's few episodes, and 4 passes at lr 3e-4 barely moved the policy)."""
    minibatches: int = 4
    """Minibatches per pass."""
    norm_adv: bool = True
    """Normalise the advantages within each minibatch."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip of actor and critic together."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.gae_lambda <= 1.0 or self.clip <= 0.0:
            raise ConfigError("ppo: gae_lambda must lie in [0, 1] and clip be > 0")
        if self.update_epochs < 1 or self.minibatches < 1:
            raise ConfigError("ppo: update_epochs and minibatches must be >= 1")


# ---------------------------------------------------------------------------- maths
def gae(
    reward: np.ndarray,
    value: np.ndarray,
    next_value: np.ndarray,
    terminated: np.ndarray,
    last: np.ndarray,
    gamma: float | np.ndarray,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(advantages, returns) of R transitions laid out experience after experience, each
    in time order; ``last[k]`` marks an experience's last transition. ``gamma`` is one
    discount, or one per transition (γ^K of a K-step transition)."""
    adv = np.zeros(len(reward), np.float64)
    running = 0.0
    for k in range(len(reward) - 1, -1, -1):
        if last[k]:
            running = 0.0
        keep = 0.0 if terminated[k] else 1.0
        g = gamma if isinstance(gamma, float) else float(gamma[k])
        delta = reward[k] + g * keep * next_value[k] - value[k]
        running = delta + g * lam * keep * running
        adv[k] = running
    return adv.astype(np.float32), (adv + value).astype(np.float32)


def clipped_policy_loss(
    logp: torch.Tensor, logp_old: torch.Tensor, adv: torch.Tensor, clip: float
) -> torch.Tensor:
    """Per row: max(-A ρ, -A clip(ρ, 1-ε, 1+ε)), ρ = exp(logp - logp_old)."""
    ratio = torch.exp(logp - logp_old)
    return torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - clip, 1.0 + clip))


def ratio_diagnostics(
    logp: torch.Tensor, logp_old: torch.Tensor, clip: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per row, for the log: whether ρ = exp(logp - logp_old) lies outside [1-ε, 1+ε]
    (1.0 or 0.0; its mean is the clip fraction), and the estimate (ρ - 1) - log ρ of the
    KL divergence from the old policy (≥ 0, its mean is the approx KL)."""
    log_ratio = logp - logp_old
    ratio = torch.exp(log_ratio)
    return ((ratio - 1.0).abs() > clip).to(torch.float32), (ratio - 1.0) - log_ratio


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
        s = torch.from_numpy(obs.states)[None]
        logits = stacked_mlp(self._layers[0], s)[0].numpy()
        values = stacked_mlp(self._layers[1], s)[0, :, 0].numpy()
        probs = softmax_np(logits)
        actions = probs.argmax(axis=1).astype(np.int64)
        explored = np.zeros(self.n_pursuers, bool)
        if rngs is not None:
            cum = np.cumsum(probs.astype(np.float64), axis=1)
            for n, rng in enumerate(rngs):
                a = int(np.searchsorted(cum[n], rng.random() * cum[n, -1], side="right"))
                actions[n] = min(a, probs.shape[1] - 1)
            explored = actions != probs.argmax(axis=1)
        return actions, None, probs, values, explored

    def _outputs_per_agent(self, obs: Obs):
        if self._singles is None:
            self._singles = (self.actor.agent_module(0).requires_grad_(False),
                             self.critic.agent_module(0).requires_grad_(False))  # fmt: skip
        s = torch.from_numpy(obs.states)
        actor, critic = self._singles
        logits = torch.stack([actor(s[n : n + 1])[0] for n in range(self.n_pursuers)]).numpy()
        values = torch.stack([critic(s[n : n + 1])[0, 0] for n in range(self.n_pursuers)])
        probs = softmax_np(logits)
        return probs.argmax(axis=1), None, probs, values.numpy(), np.zeros(self.n_pursuers, bool)


# ---------------------------------------------------------------------------- learner
class Learner(BaselineLearner):
    shared_files = ("actor", "critic")

    def _capacity(self) -> int:
        return self.spec.n_pursuers * self.spec.train.episodes_per_epoch

    def _build(self, gen: torch.Generator) -> None:
        hidden = self.spec.dqn.hidden
        self.actor = StackedQNet(n_agents=1, in_dim=self.s_dim, hidden=hidden, generator=gen)
        self.critic = StackedQNet(n_agents=1, in_dim=self.s_dim, hidden=hidden, n_actions=1,
                                  generator=gen)  # fmt: skip
        params = [*self.actor.parameters(), *self.critic.parameters()]
        self.opt = torch.optim.Adam(params, lr=self.spec.dqn.lr, eps=1e-5)
        self.networks = {"actor": self.actor, "critic": self.critic}

    def _make_policy(self) -> Policy:
        return Policy(actor=self.actor, critic=self.critic, **self.policy_kwargs())

    def _forward(self, s_RS: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits (R, A), V (R,)) of the shared actor and critic."""
        return self.actor(s_RS[None])[0], self.critic(s_RS[None])[0, :, 0]

    def update(self, epoch: int, *, epsilon: float = 0.0) -> BaselineUpdateRecord:
        cfg, dqn, buf = self.cfg, self.spec.dqn, self.buffer
        lengths = buf.entry_lengths()
        pos = np.repeat(np.arange(len(lengths)), lengths)
        k = np.concatenate([np.arange(n) for n in lengths])
        last = np.zeros(len(pos), bool)
        last[np.cumsum(lengths) - 1] = True
        jb = buf.sample_rows(pos, k)
        agent = jb.rows.agent
        with torch.no_grad():
            s = self.own(self.states(jb, next_state=False, grad=False)["s"], jb)
            s_next = self.own(self.states(jb, next_state=True, grad=False)["s"], jb)
            logits, v = self._forward(s)
            v_next = self._forward(s_next)[1]
            act = torch.from_numpy(jb.rows.action)
            logp_old = torch.log_softmax(logits, 1).gather(1, act[:, None])[:, 0]
        r = self.rewards(jb).numpy()
        gamma = dqn.gamma if dqn.discount == "decision" else self.discount(jb).double().numpy()
        adv_np, ret_np = gae(r, v.numpy(), v_next.numpy(), jb.rows.terminated, last,
                             gamma, cfg.gae_lambda)  # fmt: skip
        adv_all, ret_all = torch.from_numpy(adv_np), torch.from_numpy(ret_np)
        names = ("critic", "actor", "entropy", "clip_fraction", "approx_kl")
        sums = {key: np.zeros(self.n) for key in names}
        counts = np.zeros(self.n)
        steps = 0
        rows = len(pos)
        for _ in range(cfg.update_epochs):
            perm = self.rng.permutation(rows)
            for mb in np.array_split(perm, min(cfg.minibatches, rows)):
                mjb = buf.sample_rows(pos[mb], k[mb])
                s_mb = self.own(self.states(mjb, next_state=False, grad=True)["s"], mjb)
                logits_mb, v_mb = self._forward(s_mb)
                logp_all = torch.log_softmax(logits_mb, 1)
                logp = logp_all.gather(1, act[mb][:, None])[:, 0]
                ent = -(logp_all.exp() * logp_all).sum(1)
                adv = adv_all[mb]
                if cfg.norm_adv and len(mb) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg = clipped_policy_loss(logp, logp_old[mb], adv, cfg.clip)
                v_loss = 0.5 * (v_mb - ret_all[mb]).pow(2)
                loss = pg.mean() + cfg.vf_coef * v_loss.mean() - cfg.ent_coef * ent.mean()
                self.opt.zero_grad(set_to_none=True)
                self.feature_opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(
                    [*self.actor.parameters(), *self.critic.parameters()], cfg.max_grad_norm
                )
                self.opt.step()
                if self.spec.cognition.train_cognition:
                    torch.nn.utils.clip_grad_norm_(self.feature_net.parameters(), cfg.max_grad_norm)
                    self.feature_opt.step()
                steps += 1
                with torch.no_grad():
                    clipped, kl = ratio_diagnostics(logp, logp_old[mb], cfg.clip)
                    per_row = {"critic": v_loss, "actor": pg, "entropy": ent,
                               "clip_fraction": clipped, "approx_kl": kl}  # fmt: skip
                a_mb = agent[mb]
                for key, val in per_row.items():
                    np.add.at(sums[key], a_mb, val.detach().numpy().astype(np.float64))
                np.add.at(counts, a_mb, 1.0)
        figures = {key: (val / np.maximum(counts, 1.0))[None].astype(np.float32)
                   for key, val in sums.items()}  # fmt: skip
        chosen = np.stack(buf.own_positions(self.n))
        record = self.record(epoch, epsilon, chosen, figures, steps)
        buf.clear()  # on-policy: nothing of this epoch is learned from twice
        self.policy.refresh()
        return record
