"""T3OMVP baseline (Yuan et al., Electronics 2022): QMIX over transformer agents with an
observation-constrained, team-merged view. Published on a 13 x 13 grid world; this is
our SUMO adaptation (README, "Baselines").

**View.** A pursuer sees an evader when the evader's lane is within ``view_hops`` lane
changes of its own along the road graph (RT, either direction: the lane itself, the
lanes it leads to and the lanes leading into it): "along road lines". The team merges
what its members see: an evader seen by any pursuer is visible to all, with its true
loc; an unseen one shows as zeros with its visible flag 0. Teammates are always seen.

**Agent (UPDeT-style, shared by all pursuers).** Pursuer i's input is a sequence of
entity tokens: itself, its N-1 teammates, the M evaders, and F. An entity token holds
its [loc, visible, captured] over the last ``history`` frames (t, t-1, .., clamped at
frame 0), its type (self / teammate / evader), whether it is pursuer i's target (the
nearest uncaptured evader, as for every baseline) and t; F enters through its own
projection. ``blocks`` transformer encoder layers (``embed`` wide, ``heads`` heads) and
a linear head on the self token give Q_i(o_i, ·) over the three turns.

**Mixer (QMIX).** Q_tot = elu(q W1 + b1) W2 + V(g) with W1 = |H1(g)| and W2 = |H2(g)|
from hypernetworks on the global state g (``hyper_hidden`` wide): the mixing weights
are never negative, so Q_tot is monotonic in every Q_i.

**Update.** A transition is one pursuer's junction segment [t0, t1): every pursuer's
chosen Q_i(a_i(t0)) (their turns in effect at t0) is mixed with g(t0), and the target is

    y = r̄·scale + γ (1 - terminated) Mixer'(max_a Q'_i(o_i(t1), a), g(t1))

with r̄ the team's mean reward over the segment. Adam (lr 1e-3), ε-greedy acting
(ε to 0.01), γ 0.95, the target networks copied every ``target_update_every`` gradient
steps (the original: every 4,000 environment steps), ``batch_size`` transitions per step
in total, drawn evenly from the pursuers.
"""

from __future__ import annotations

import functools
import math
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
    epsilon_greedy,
    seeded_init_all_,
)
from pepcrl_tools.agents.networks import N_ACTIONS
from pepcrl_tools.agents.t3omvp_frozen import AgentMath, FrozenAgent
from pepcrl_tools.sim.config import ConfigError

DEFAULTS: dict[str, Any] = {"lr": 1e-4, "batch_size": 32, "gamma": 0.95, "eps_end": 0.01}
"""T3OMVP's own settings: lr 1e-4, batch 32, γ 0.95, ε down to 0.01. At lr 1e-3 (the
default until session 17) its greedy policies went state-blind on grid3x3: at P6-E3 and
P7-E4 always straight, Q-values' sd over frames 0.0001 and 0.003, at P8-E5 never right.
At 1e-4 (seed 1, the Table III sweep's budget, 100 point-capture episodes from seed 7,
``experiments/t3omvp_lr.sh``) every policy uses all three turns and SR is level or above
in each scenario: P6-E3 0.40 -> 0.47 (dSR +0.07 [-0.07, +0.21]), P7-E4 0.30 -> 0.48
(+0.18 [+0.05, +0.31]), P8-E5 0.27 -> 0.34 (+0.07 [-0.04, +0.18])."""


@dataclass(frozen=True, kw_only=True)
class Config(BaselineConfig):
    """T3OMVP's own settings."""

    embed: int = 250
    """Transformer width (UPDeT-style agent)."""
    heads: int = 5
    """Attention heads."""
    blocks: int = 2
    """Transformer encoder layers."""
    history: int = 5
    """Frames of each entity's history in its token."""
    hyper_hidden: int = 128
    """Hidden width of the mixer's hypernetworks."""
    mix_embed: int = 32
    """Width of the mixing layer."""
    view_hops: int = 1
    """An evader is seen within this many lane changes along RT."""
    target_update_every: int = 200
    """Gradient steps between hard copies of agent and mixer into their targets."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.embed % self.heads:
            raise ConfigError("t3omvp: embed must be a multiple of heads")
        if self.history < 1 or self.view_hops < 0 or self.target_update_every < 1:
            raise ConfigError("t3omvp: history, target_update_every >= 1 and view_hops >= 0")


# ---------------------------------------------------------------------------- the view
def reach_matrix(rt: np.ndarray, hops: int) -> np.ndarray:
    """bool (L, L): lane j within ``hops`` lane changes of lane i along RT, either way."""
    adj = (np.asarray(rt) > 0) | (np.asarray(rt).T > 0)
    reach = np.eye(adj.shape[0], dtype=bool)
    for _ in range(hops):
        reach = reach | ((reach.astype(np.int64) @ adj.astype(np.int64)) > 0)
    return reach


def lane_of(loc: np.ndarray, bits: int) -> np.ndarray:
    """int64 (...): the lane index encoded in loc's leading code bits (MSB first)."""
    weights = 2 ** np.arange(bits - 1, -1, -1, dtype=np.int64)
    return (np.rint(loc[..., :bits]).astype(np.int64) * weights).sum(-1)


def team_view(
    reach: np.ndarray, lane_p: np.ndarray, lane_e: np.ndarray, captured: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(seen (..., N, M) by each pursuer, merged (..., M) by the team); captured
    evaders are never seen."""
    seen = reach[lane_p[..., :, None], lane_e[..., None, :]] & ~captured[..., None, :]
    return seen, seen.any(axis=-2)


def entity_frames(
    loc_p: np.ndarray, loc_e: np.ndarray, merged: np.ndarray, captured: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: pursuer features (..., N, d + 2) = [loc, 1, 0] and evader features
    (..., M, d + 2) = [loc · seen, seen, captured] (an unseen evader is all zeros but
    its captured flag)."""
    ones = np.ones((*loc_p.shape[:-1], 1), np.float32)
    p = np.concatenate([loc_p, ones, np.zeros_like(ones)], -1).astype(np.float32)
    seen = merged.astype(np.float32)[..., None]
    e = np.concatenate([loc_e * seen, seen, captured.astype(np.float32)[..., None]], -1)
    return p, e.astype(np.float32)


def token_table(
    p_BHNx: np.ndarray, e_BHMx: np.ndarray, targets_BN: np.ndarray, t_B: np.ndarray,
    time_scale: float, route_BN3: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Every distinct entity token of a frame and where each pursuer's sequence takes its
    tokens from: (table (B, 2N + 2M, X), index (B, N, N + M)), with
    ``table[b, index[b, i]]`` pursuer i's tokens (the learner's agents gather them in
    ``AgentMath.table_q``).

    A token is [history of features, type (self, teammate, evader), is-target,
    t / time_scale] (then, with ``route_BN3``, the route features: pursuer i's toward
    its target in its self token, zeros elsewhere). The table holds each pursuer as
    self (rows 0..N-1) and as teammate (N..2N-1), and each evader as nobody's target
    (2N..2N+M-1) and as the target (2N+M..2N+2M-1); pursuer i's sequence is itself,
    its teammates in index order, then the evaders."""
    b, h, n, x = p_BHNx.shape
    m = e_BHMx.shape[2]
    hx = h * x
    table = np.zeros((b, 2 * n + 2 * m, hx + 5 + (0 if route_BN3 is None else 3)), np.float32)
    p_BNX = p_BHNx.transpose(0, 2, 1, 3).reshape(b, n, hx)
    e_BMX = e_BHMx.transpose(0, 2, 1, 3).reshape(b, m, hx)
    table[:, :n, :hx] = table[:, n : 2 * n, :hx] = p_BNX  # as self and as teammate
    table[:, 2 * n : 2 * n + m, :hx] = table[:, 2 * n + m :, :hx] = e_BMX
    table[:, :n, hx] = 1.0  # the one-hot kind: self, teammate, evader
    table[:, n : 2 * n, hx + 1] = 1.0
    table[:, 2 * n :, hx + 2] = 1.0
    table[:, 2 * n + m :, hx + 3] = 1.0  # is the target
    table[:, :, hx + 4] = (t_B / time_scale).astype(np.float32)[:, None]
    if route_BN3 is not None:
        table[:, :n, hx + 5 :] = route_BN3
    hit = np.asarray(targets_BN)[:, :, None] == np.arange(m)[None, None, :]  # (B, N, M)
    index = np.empty((b, n, n + m), np.int64)
    index[:, :, :n] = _mates(n)
    index[:, :, n:] = 2 * n + np.arange(m) + m * hit
    return table, index


@functools.cache
def _mates(n: int) -> np.ndarray:
    """int64 (N, N): pursuer i's self row i, then its teammates' rows N + j (j != i, in
    order), of :func:`token_table`."""
    c = np.arange(n)
    mates = np.where(c == 0, c[:, None], n + c - (c <= c[:, None])).astype(np.int64)
    mates.setflags(write=False)
    return mates


# ---------------------------------------------------------------------------- networks
class TransformerAgent(nn.Module):
    """Q_i(o_i, ·) from pursuer i's entity tokens and F (shared by every pursuer)."""

    def __init__(self, *, token_dim: int, feature_dim: int, cfg: Config,
                 generator: torch.Generator) -> None:  # fmt: skip
        super().__init__()
        self.embed = nn.Linear(token_dim, cfg.embed)
        self.embed_f = nn.Linear(feature_dim, cfg.embed)
        layer = nn.TransformerEncoderLayer(
            cfg.embed, cfg.heads, dim_feedforward=2 * cfg.embed, dropout=0.0, batch_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, cfg.blocks, enable_nested_tensor=False)
        self.q_head = nn.Linear(cfg.embed, N_ACTIONS)
        seeded_init_all_(self, generator)

    def forward(self, tokens_BNTX: torch.Tensor, f_BD: torch.Tensor) -> torch.Tensor:
        """(B, N, A): every pursuer's Q-values (pursuer i from its own tokens)."""
        b, n, t, _ = tokens_BNTX.shape
        x = self.embed(tokens_BNTX)
        f = self.embed_f(f_BD)[:, None, None, :].expand(b, n, 1, -1)
        seq = torch.cat([x, f], dim=2).reshape(b * n, t + 1, -1)
        return self.q_head(self.encoder(seq)[:, 0]).view(b, n, N_ACTIONS)


class QMixer(nn.Module):
    """Q_tot = elu(q |W1(g)| + b1(g)) |W2(g)| + V(g) (Rashid et al. 2018)."""

    def __init__(self, *, n_agents: int, state_dim: int, cfg: Config,
                 generator: torch.Generator) -> None:  # fmt: skip
        super().__init__()
        self.n, self.k = n_agents, cfg.mix_embed
        hh = cfg.hyper_hidden
        self.hyper_w1 = nn.Sequential(nn.Linear(state_dim, hh), nn.ReLU(),
                                      nn.Linear(hh, n_agents * cfg.mix_embed))  # fmt: skip
        self.hyper_b1 = nn.Linear(state_dim, cfg.mix_embed)
        self.hyper_w2 = nn.Sequential(nn.Linear(state_dim, hh), nn.ReLU(),
                                      nn.Linear(hh, cfg.mix_embed))  # fmt: skip
        self.value = nn.Sequential(nn.Linear(state_dim, cfg.mix_embed), nn.ReLU(),
                                   nn.Linear(cfg.mix_embed, 1))  # fmt: skip
        seeded_init_all_(self, generator)

    def weights(self, g_BG: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(W1 (B, N, K), W2 (B, K)): the non-negative mixing weights."""
        w1 = torch.abs(self.hyper_w1(g_BG)).view(-1, self.n, self.k)
        return w1, torch.abs(self.hyper_w2(g_BG))

    def forward(self, q_BN: torch.Tensor, g_BG: torch.Tensor) -> torch.Tensor:
        """(B,): Q_tot."""
        w1, w2 = self.weights(g_BG)
        hidden = nn.functional.elu(torch.bmm(q_BN[:, None, :], w1)[:, 0] + self.hyper_b1(g_BG))
        return (hidden * w2).sum(1) + self.value(g_BG)[:, 0]


# ---------------------------------------------------------------------------- policy
class Policy(BaselinePolicy):
    def __init__(self, *, agent: TransformerAgent, cfg: Config, **kw: Any) -> None:
        super().__init__(**kw)
        self.agent, self.cfg = agent, cfg
        self.reach = reach_matrix(self.map.rt, cfg.view_hops)
        self._hist: list[tuple[np.ndarray, np.ndarray]] = []
        self._net: FrozenAgent | None = None

    def _refresh(self) -> None:
        self._net = None

    def reset(self, seed: int | None = None) -> None:
        del seed
        self._hist = []

    def table(self, obs: Obs) -> tuple[np.ndarray, np.ndarray]:
        """This frame's :func:`token_table` (B = 1), with the history kept since reset."""
        n = self.n_pursuers
        _, merged = team_view(self.reach, obs.lane_p, obs.lane_e, obs.captured)
        self._hist.append(entity_frames(obs.loc[:n], obs.loc[n:], merged, obs.captured))
        h = self.cfg.history
        idx = [max(0, len(self._hist) - 1 - k) for k in range(h)]
        p = np.stack([self._hist[i][0] for i in idx])[None]
        e = np.stack([self._hist[i][1] for i in idx])[None]
        route = None if obs.route is None else obs.route[None]
        return token_table(p, e, obs.targets[None], np.array([obs.t]), self.time_scale, route)

    def tokens(self, obs: Obs) -> np.ndarray:
        """(1, N, N + M, X): this frame's tokens (:meth:`table` gathered)."""
        table, index = self.table(obs)
        return table[0][index]

    def _q(self, obs: Obs, per_agent: bool) -> np.ndarray:
        """(N, A): Q_i of every pursuer, in one call of the frozen agent or one per pursuer."""
        if self._net is None:
            self._net = FrozenAgent(self.agent)
        net = self._net
        f = torch.from_numpy(obs.feature)
        if not per_agent:
            table, index = self.table(obs)
            return net.decide(torch.from_numpy(table[0]), torch.from_numpy(index[0]), f).numpy()
        tok = torch.from_numpy(self.tokens(obs))
        return torch.cat(
            [net(tok[:, i : i + 1], f[None])[0] for i in range(self.n_pursuers)]
        ).numpy()

    def _outputs(self, obs: Obs, epsilon: float, rngs: Sequence[np.random.Generator] | None):
        q = self._q(obs, per_agent=False)
        actions, explored = epsilon_greedy(q, epsilon, rngs)
        return actions, q, None, q.max(axis=1), explored

    def _outputs_per_agent(self, obs: Obs):
        q = self._q(obs, per_agent=True)
        return q.argmax(axis=1), q, None, q.max(axis=1), np.zeros(self.n_pursuers, bool)


# ---------------------------------------------------------------------------- learner
class Learner(BaselineLearner):
    shared_files = ("agent", "mixer")

    def _build(self, gen: torch.Generator) -> None:
        cfg, d = self.cfg, self.map.loc_dim
        token_dim = cfg.history * (d + 2) + 5 + (3 if self.route else 0)
        f_dim = self.spec.cognition.feature_dim

        def agent() -> TransformerAgent:
            return TransformerAgent(token_dim=token_dim, feature_dim=f_dim, cfg=cfg, generator=gen)

        def mixer() -> QMixer:
            return QMixer(n_agents=self.n, state_dim=self.g_dim, cfg=cfg, generator=gen)

        self.agent, self.agent_target = agent(), agent()
        # eval mode changes nothing here (no dropout, no batch norm); the per-step
        # decisions run FrozenAgent, not the module
        self.agent.eval()
        self.agent_target.eval()
        self.mixer, self.mixer_target = mixer(), mixer()
        self._sync_targets()
        self.params = [*self.agent.parameters(), *self.mixer.parameters()]
        self.opt = torch.optim.Adam(self.params, lr=self.spec.dqn.lr)
        self.reach = reach_matrix(self.map.rt, cfg.view_hops)
        self.networks = {"agent": self.agent, "agent_target": self.agent_target,
                         "mixer": self.mixer, "mixer_target": self.mixer_target}  # fmt: skip

    def _sync_targets(self) -> None:
        self.agent_target.load_state_dict(self.agent.state_dict())
        self.mixer_target.load_state_dict(self.mixer.state_dict())
        self.agent_target.requires_grad_(False)
        self.mixer_target.requires_grad_(False)

    def _make_policy(self) -> Policy:
        return Policy(agent=self.agent, cfg=self.cfg, **self.policy_kwargs())

    def batch_table(
        self, jb: JointBatch, *, next_state: bool, route: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(table (B, 2N + 2M, X), index (B, N, N + M)): every pursuer's tokens at t0 (or
        t1) of each row, as :func:`token_table` (``route``: that side's route features,
        :meth:`states`' 'route')."""
        t = jb.t1 if next_state else jb.t0
        bits = self.map.codes.shape[1]
        ps, es = [], []
        for k in range(self.cfg.history):
            lp, le, lane_p, cap, _ = self.buffer.frames(jb.episode, t - k)
            _, merged = team_view(self.reach, lane_p, lane_of(le, bits), cap)
            p, e = entity_frames(lp, le, merged, cap)
            ps.append(p)
            es.append(e)
        tg = jb.rows.next_targets if next_state else jb.rows.targets
        rt = None if route is None else route.numpy()
        table, index = token_table(np.stack(ps, 1), np.stack(es, 1), tg.astype(np.int64), t,
                                   self.cfg.time_scale, rt)  # fmt: skip
        return torch.from_numpy(table), torch.from_numpy(index)

    def q_tot(self, jb: JointBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(Q_tot (B,) of the logged joint turns at t0, target y (B,)). The agents run
        :meth:`AgentMath.table_q`: the module's function, on each frame's distinct tokens."""
        with torch.no_grad():
            nxt = self.states(jb, next_state=True, grad=False)
            table2, index2 = self.batch_table(jb, next_state=True, route=nxt.get("route"))
            q2 = AgentMath(self.agent_target).table_q(table2, index2, nxt["f"])
            team = torch.from_numpy(jb.joint_reward).mean(1) * self.spec.dqn.reward_scale
            y = team + self.discount(jb) * self.not_terminated(jb) * self.mixer_target(
                q2.max(dim=2).values, nxt["g"]
            )
        now = self.states(jb, next_state=False, grad=True)
        table, index = self.batch_table(jb, next_state=False, route=now.get("route"))
        q = AgentMath(self.agent, live=True).table_q(table, index, now["f"])
        chosen = q.gather(2, torch.from_numpy(jb.joint_action)[..., None])[..., 0]
        return self.mixer(chosen, now["g"]), y

    def gradient_step(self, jb: JointBatch, bsz: int) -> dict[str, np.ndarray]:
        """One QMIX step on the joint rows (``bsz`` per pursuer, unused here)."""
        qt, y = self.q_tot(jb)
        rows = 0.5 * (y - qt).pow(2)
        self.step_(rows.mean(), self.params, self.opt, features=True)
        self.grad_steps += 1
        if self.grad_steps % self.cfg.target_update_every == 0:
            self._sync_targets()

        def per_agent(x: torch.Tensor) -> np.ndarray:
            return x.detach().view(self.n, -1).mean(1).numpy()

        return {"critic": per_agent(rows), "td_abs": per_agent((y - qt).abs()),
                "q_tot": per_agent(qt)}  # fmt: skip

    def draw_size(self) -> int:
        """A joint sample: batch_size rows in all, split over the pursuers."""
        return max(1, math.ceil(self.spec.dqn.batch_size / self.n))
