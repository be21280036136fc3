"""What the six baselines share, so each algorithm's own file holds only its algorithm.

Every baseline (``agents/dqn.py``, ``ppo.py``, ``ddpg.py``, ``maddpg.py``,
``td3_dmap.py``, ``t3omvp.py``) runs in PEPCRL-MVP's world with its reward (eq. 14) and
its junction decisions, and like b-mvp has no attention: each pursuer targets its
nearest uncaptured evader. A pursuer's local state is

    s^n = [t / time_scale, loc_n, loc_target(n), F]          (S = 1 + 2d + D)

(no W_g), and the centralised parts (MADDPG's critics, T3OMVP's mixer) see the global
state

    g = [t / time_scale, loc_1..loc_N, loc_e1..loc_eM, captured_1..M, F]

F is the traffic feature of PEPCRL's cognition module (a CNN over RT and an FC over
BV_t, :class:`~pepcrl_tools.agents.networks.CognitionNet`; its attention part is unused),
trained through each baseline's value loss.

Shared here:

* :class:`BaselineSpec`: :class:`~pepcrl_tools.agents.pepcrl.LearnerSpec` plus the
  algorithm's own frozen config (stored in the manifest as ``algo_config`` and in
  every checkpoint);
* :class:`BaselineBuffer`: G (:class:`~pepcrl_tools.agents.buffer.GlobalBuffer`: one
  entry per pursuer and episode, one transition per junction segment) with what
  centralised learners need besides a row's own transition: every pursuer's action on
  the segment's first frame and every pursuer's reward summed over the segment;
* :class:`BaselinePolicy`: per-step inference for all N pursuers in one batched call
  (``act``) and the per-agent reference loop (``act_per_agent``);
* :class:`BaselineLearner`: the parts of a learner that Algorithm 2's loop
  (:class:`~pepcrl_tools.agents.train.Algorithm2`), the replay and the recorders use:
  ``buffer``, ``update(epoch, epsilon=)``, ``explore_rngs``, ``save_checkpoint``.

Sampling: an update draws, for every gradient step and pursuer n, ``batch_size``
transitions uniformly among pursuer n's own transitions in G (row block n of the batch
is pursuer n's); shared networks see all N blocks, per-agent networks their own.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from pepcrl_tools.agents.buffer import GlobalBuffer, TransitionBatch
from pepcrl_tools.agents.checkpoint import (
    CheckpointEntry,
    CheckpointError,
    read_state_file,
    write_cognition_file,
    write_state_file,
)
from pepcrl_tools.agents.config import _Serializable
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.networks import N_ACTIONS, CognitionNet, FrozenCognition
from pepcrl_tools.agents.pepcrl import Decision, LearnerSpec, UpdateRecord, _seed_for
from pepcrl_tools.sim.config import ConfigError
from pepcrl_tools.sim.targets import nearest_targets
from pepcrl_tools.sim.types import StepFrame

CHECKPOINT_FORMAT = 1


# ---------------------------------------------------------------------------- config
@dataclass(frozen=True, kw_only=True)
class BaselineConfig(_Serializable):
    """Settings every baseline has; each algorithm's config extends this one."""

    time_scale: float = 800.0
    """t is divided by this in the states (st = 800 steps of Table I)."""

    def __post_init__(self) -> None:
        if self.time_scale <= 0.0:
            raise ConfigError("algo: time_scale must be > 0")


@dataclass(frozen=True, kw_only=True)
class BaselineSpec(LearnerSpec):
    """A baseline learner's shapes and settings: the shared configs plus its own."""

    algo_cfg: Any = None
    """The algorithm's frozen config (a :class:`BaselineConfig` subclass)."""

    def to_dict(self) -> dict[str, Any]:
        return {**super().to_dict(), "algo_config": self.algo_cfg.to_dict()}


def global_state_dim(n: int, m: int, loc_dim: int, feature_dim: int) -> int:
    return 1 + (n + m) * loc_dim + m + feature_dim


def local_state_dim(loc_dim: int, feature_dim: int) -> int:
    return 1 + 2 * loc_dim + feature_dim


# ---------------------------------------------------------------------------- records
@dataclass(kw_only=True)
class BaselineUpdateRecord(UpdateRecord):
    """An update of a baseline: the common record (``dqn_loss`` holds the TD, critic or
    value loss; ``pn_scores`` are NaN and ``is_weights`` 1: no prioritization) plus its
    actor loss, its policy entropy and further named per-agent figures."""

    actor_loss: np.ndarray
    """float32 (N,): mean actor (policy) loss on pursuer n's rows (0 without an actor)."""
    entropy: np.ndarray
    """float32 (N,): mean policy entropy on pursuer n's rows (0 without an actor)."""
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    """Named float32 (N,) figures (e.g. PPO's clip fraction, QMIX's mean Q_tot)."""


def discounts(gamma: float, mode: str, duration: np.ndarray) -> torch.Tensor:
    """(B,) float32 bootstrap discounts: γ^duration for ``mode`` 'step', else γ."""
    if mode == "step":
        steps = torch.from_numpy(np.asarray(duration, np.int64)).to(torch.float64)
        return torch.pow(torch.tensor(gamma, dtype=torch.float64), steps).to(torch.float32)
    return torch.full((len(duration),), gamma)


# ---------------------------------------------------------------------------- buffer
@dataclass(frozen=True, kw_only=True)
class JointBatch:
    """Rows of :meth:`BaselineBuffer.sample_rows`: each row's own transition plus the
    whole team at the transition's two frames."""

    rows: TransitionBatch
    t0: np.ndarray
    """int64 (B,): frame (= step) of s."""
    t1: np.ndarray
    """int64 (B,): frame of s'."""
    joint_action: np.ndarray
    """int64 (B, N): the turn each pursuer had chosen on frame t0."""
    joint_reward: np.ndarray
    """float32 (B, N): each pursuer's reward summed over the steps t0 .. t1-1."""
    episode: np.ndarray
    """int64 (B,): the buffer's episode id of each row (for :meth:`BaselineBuffer.frames`)."""


class BaselineBuffer(GlobalBuffer):
    """G with joint views of a transition, and ``clear`` for on-policy learners."""

    def clear(self) -> None:
        """Drop every entry (PPO, after each update); entry ids keep counting."""
        self._entries.clear()
        self._episodes.clear()
        self._refs.clear()
        self._pn_cache = None

    def own_positions(self, n_agents: int) -> list[np.ndarray]:
        """Per pursuer, the positions of its entries in G."""
        agents = self.entry_agents()
        return [np.flatnonzero(agents == n) for n in range(n_agents)]

    def draw(
        self, rng: np.random.Generator, n_agents: int, batch: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(positions (N, B), transition indices (N, B)): row block n uniform over
        pursuer n's own transitions."""
        lengths = self.entry_lengths()
        pos_NB = np.empty((n_agents, batch), np.int64)
        t_NB = np.empty((n_agents, batch), np.int64)
        for n, own in enumerate(self.own_positions(n_agents)):
            if own.size == 0:
                raise RuntimeError(f"G holds no experience of pursuer {n}")
            cum = np.cumsum(lengths[own])
            k = rng.integers(int(cum[-1]), size=batch)
            which = np.searchsorted(cum, k, side="right")
            pos_NB[n] = own[which]
            t_NB[n] = k - (cum[which] - lengths[own][which])
        return pos_NB, t_NB

    def sample_rows(self, positions: np.ndarray, steps: np.ndarray) -> JointBatch:
        """The rows of :meth:`gather` with their frames and the team's actions and rewards."""
        positions = np.asarray(positions, np.int64).ravel()
        steps = np.asarray(steps, np.int64).ravel()
        rows = self.gather(positions, steps)
        b = positions.shape[0]
        t0 = np.empty(b, np.int64)
        t1 = np.empty(b, np.int64)
        ep_id = np.empty(b, np.int64)
        for i, (p, k) in enumerate(zip(positions.tolist(), steps.tolist(), strict=True)):
            e = self._entries[p]
            t0[i], t1[i], ep_id[i] = e.segments.start[k], e.segments.end[k], e.episode_id
        n = rows.loc_p.shape[1]
        joint_action = np.empty((b, n), np.int64)
        joint_reward = np.empty((b, n), np.float32)
        for eid in np.unique(ep_id):
            sel = np.flatnonzero(ep_id == eid)
            ep = self._episodes[int(eid)]
            joint_action[sel] = ep.actions[t0[sel]]
            if self.step_gamma is None:
                cum = np.concatenate(
                    [np.zeros((1, n)), np.cumsum(ep.rewards, 0, dtype=np.float64)]
                )
                joint_reward[sel] = (cum[t1[sel]] - cum[t0[sel]]).astype(np.float32)
            else:
                g = self.step_gamma
                for i in sel.tolist():
                    seg = ep.rewards[t0[i] : t1[i]].astype(np.float64)
                    joint_reward[i] = (g ** np.arange(len(seg)) @ seg).astype(np.float32)
        return JointBatch(rows=rows, t0=t0, t1=t1, joint_action=joint_action,
                          joint_reward=joint_reward, episode=ep_id)  # fmt: skip

    def frames(
        self, episode: np.ndarray, frame: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(loc_p (B, N, d), loc_e (B, M, d), lane_p (B, N), captured (B, M), bv (B, L)) at
        arbitrary frames of stored episodes (clamped to 0; T3OMVP's history)."""
        episode = np.asarray(episode, np.int64)
        frame = np.maximum(np.asarray(frame, np.int64), 0)
        first = self._episodes[int(episode[0])]
        b = episode.shape[0]
        parts = (first.loc_p, first.loc_e, first.lane_p, first.captured, first.bv)
        out = [np.empty((b, *a.shape[1:]), a.dtype) for a in parts]
        for eid in np.unique(episode):
            sel = np.flatnonzero(episode == eid)
            ep = self._episodes[int(eid)]
            for o, a in zip(out, (ep.loc_p, ep.loc_e, ep.lane_p, ep.captured, ep.bv), strict=True):
                o[sel] = a[frame[sel]]
        return out[0], out[1], out[2], out[3], out[4]


# ---------------------------------------------------------------------------- states
def local_states(
    t_B: torch.Tensor,
    loc_p_BNd: torch.Tensor,
    loc_e_BMd: torch.Tensor,
    f_BD: torch.Tensor,
    targets_BN: torch.Tensor,
    time_scale: float,
) -> torch.Tensor:
    """(B, N, S): s^n = [t / time_scale, loc_n, loc_target(n), F]; loc_target 0 with no target."""
    b, n, d = loc_p_BNd.shape
    safe_BN = targets_BN.clamp(min=0)
    loc_t_BNd = torch.gather(loc_e_BMd, 1, safe_BN[..., None].expand(b, n, d))
    loc_t_BNd = loc_t_BNd * (targets_BN >= 0)[..., None].to(loc_t_BNd.dtype)
    t_BN1 = (t_B.to(torch.float32) / time_scale)[:, None, None].expand(b, n, 1)
    return torch.cat([t_BN1, loc_p_BNd, loc_t_BNd, f_BD[:, None, :].expand(b, n, -1)], dim=2)


def global_states(
    t_B: torch.Tensor,
    loc_p_BNd: torch.Tensor,
    loc_e_BMd: torch.Tensor,
    captured_BM: torch.Tensor,
    f_BD: torch.Tensor,
    time_scale: float,
) -> torch.Tensor:
    """(B, G): g = [t / time_scale, every loc_n, every evader's loc, captured, F]."""
    b = loc_p_BNd.shape[0]
    return torch.cat(
        [
            (t_B.to(torch.float32) / time_scale)[:, None],
            loc_p_BNd.reshape(b, -1),
            loc_e_BMd.reshape(b, -1),
            captured_BM.to(torch.float32),
            f_BD,
        ],
        dim=1,
    )


@dataclass(frozen=True)
class Obs:
    """One frame as every baseline policy sees it (numpy float32)."""

    t: int
    loc: np.ndarray
    """(N + M, d): the pursuers' loc over the evaders'."""
    feature: np.ndarray
    """(D,): F."""
    targets: np.ndarray
    """int64 (N,): nearest uncaptured evader (-1 none)."""
    states: np.ndarray
    """(N, S): the local states."""
    captured: np.ndarray
    """bool (M,)."""
    lane_p: np.ndarray
    lane_e: np.ndarray

    def global_state(self, n: int, time_scale: float) -> np.ndarray:
        """(G,) float32: g of this frame."""
        return np.concatenate(
            [
                [self.t / time_scale],
                self.loc[:n].ravel(),
                self.loc[n:].ravel(),
                self.captured.astype(np.float32),
                self.feature,
            ]  # fmt: skip
        ).astype(np.float32)


def gumbel_max(logits_NA: np.ndarray, rngs: Sequence[np.random.Generator]) -> np.ndarray:
    """int64 (N,): one sample per row of softmax(logits) by the Gumbel-max trick, row n
    drawn from ``rngs[n]`` (the forward pass of a hard Gumbel-softmax)."""
    u = np.stack([rng.random(logits_NA.shape[1]) for rng in rngs])
    g = -np.log(-np.log(np.clip(u, 1e-12, 1.0 - 1e-12)))
    return (logits_NA + g).argmax(axis=1).astype(np.int64)


def softmax_np(x_NA: np.ndarray) -> np.ndarray:
    e = np.exp(x_NA - x_NA.max(axis=1, keepdims=True))
    return (e / e.sum(axis=1, keepdims=True)).astype(np.float32)


def hard_gumbel_softmax(logits_BA: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """(B, A): a one-hot sample of softmax(logits) whose gradient is the soft sample's
    (straight-through Gumbel-softmax, temperature 1), noise from ``generator``."""
    u = torch.rand(logits_BA.shape, generator=generator).clamp(1e-12, 1.0 - 1e-12)
    soft = torch.softmax(logits_BA - torch.log(-torch.log(u)), dim=-1)
    hard = nn.functional.one_hot(soft.argmax(-1), logits_BA.shape[-1]).to(soft.dtype)
    return hard - soft.detach() + soft


# ---------------------------------------------------------------------------- policy
class BaselinePolicy:
    """Per-step inference shared by the baselines; each algorithm implements
    :meth:`_outputs` (batched) and :meth:`_outputs_per_agent` (the reference loop).

    ``act(frame, epsilon=, rngs=)`` explores only when given one RNG per pursuer (the
    training episodes): ε-greedy for the value-based, sampling for the actors. Greedy
    otherwise (test and evaluation episodes)."""

    name: str = "baseline"

    def __init__(
        self,
        *,
        map_enc: MapEncoding,
        n_pursuers: int,
        n_evaders: int,
        algo: str,
        feature_net: CognitionNet,
        time_scale: float,
    ) -> None:
        self.map = map_enc
        self.n_pursuers = n_pursuers
        self.n_evaders = n_evaders
        self.algo = algo
        self.name = algo
        self.feature_net = feature_net
        self.time_scale = time_scale
        self._rt_LL = torch.from_numpy(map_enc.rt)
        self._frozen: FrozenCognition | None = None

    @property
    def rt_LL(self) -> torch.Tensor:
        return self._rt_LL

    def reset(self, seed: int | None = None) -> None:
        del seed

    def refresh(self) -> None:
        """Forget caches derived from the weights (call after every weight change)."""
        self._frozen = None
        self._refresh()

    def _refresh(self) -> None:
        pass

    def observe(self, frame: StepFrame) -> Obs:
        n = self.n_pursuers
        lane_p = np.asarray(frame.pursuer_lane)
        lane_e = np.asarray(frame.evader_lane)
        loc = self.map.loc(
            np.concatenate([lane_p, lane_e]), np.concatenate([frame.pursuer_pos, frame.evader_pos])
        )
        if self._frozen is None:
            self._frozen = self.feature_net.frozen(self._rt_LL)
        f_D = self._frozen.feature(np.asarray(frame.bv, dtype=np.float32)).astype(np.float32)
        tgt = nearest_targets(frame)
        loc_t = loc[n + np.maximum(tgt, 0)] * (tgt >= 0)[:, None].astype(np.float32)
        t = int(frame.step)
        s_NS = np.concatenate(
            [np.full((n, 1), t / self.time_scale, np.float32), loc[:n], loc_t,
             np.broadcast_to(f_D, (n, f_D.shape[0]))], axis=1,
        ).astype(np.float32)  # fmt: skip
        return Obs(t=t, loc=loc, feature=f_D, targets=tgt, states=s_NS,
                   captured=np.asarray(frame.evader_captured, bool), lane_p=lane_p,
                   lane_e=lane_e)  # fmt: skip

    def act(
        self,
        frame: StepFrame,
        *,
        epsilon: float = 0.0,
        rngs: Sequence[np.random.Generator] | None = None,
    ) -> Decision:
        obs = self.observe(frame)
        if rngs is not None and len(rngs) != self.n_pursuers:
            raise ValueError("exploration needs one RNG per pursuer")
        return self._decision(obs, *self._outputs(obs, epsilon, rngs), epsilon)

    def act_per_agent(self, frame: StepFrame) -> Decision:
        """The same greedy decision, one pursuer at a time (reference and benchmark)."""
        obs = self.observe(frame)
        return self._decision(obs, *self._outputs_per_agent(obs), 0.0)

    def _outputs(
        self, obs: Obs, epsilon: float, rngs: Sequence[np.random.Generator] | None
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None, np.ndarray]:
        """(actions, Q (N, A) or None, probs (N, A) or None, values (N,) or None, explored)."""
        raise NotImplementedError

    def _outputs_per_agent(
        self, obs: Obs
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None, np.ndarray]:
        raise NotImplementedError

    def _decision(
        self,
        obs: Obs,
        actions: np.ndarray,
        q: np.ndarray | None,
        probs: np.ndarray | None,
        values: np.ndarray | None,
        explored: np.ndarray,
        epsilon: float,
    ) -> Decision:
        return Decision(
            actions=np.asarray(actions, np.int64),
            targets=obs.targets,
            q_values=q,
            feature=obs.feature,
            action_probs=probs,
            values=values,
            explored=explored,
            fresh=np.ones(self.n_pursuers, dtype=bool),
            epsilon=float(epsilon),
        )


def epsilon_greedy(
    q_NA: np.ndarray, epsilon: float, rngs: Sequence[np.random.Generator] | None
) -> tuple[np.ndarray, np.ndarray]:
    """(actions, explored): argmax Q, replaced by a uniform turn with probability ε
    (one draw per pursuer from its RNG, as PEPCRL explores)."""
    actions = q_NA.argmax(axis=1).astype(np.int64)
    explored = np.zeros(q_NA.shape[0], dtype=bool)
    if epsilon > 0.0 and rngs is not None:
        for n, rng in enumerate(rngs):
            if rng.random() < epsilon:
                explored[n] = True
                actions[n] = int(rng.integers(N_ACTIONS))
    return actions, explored


def clip_stacked_(params: Sequence[nn.Parameter], n_agents: int, clip: float) -> None:
    """Clip the gradient norm of each of ``n_agents`` stacked networks on its own (the
    leading axis of every parameter is the agent), so independent agents stay
    independent; ``n_agents`` = 1 is the usual global clip."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    sq = torch.stack([g.reshape(n_agents, -1).pow(2).sum(1) for g in grads]).sum(0)
    coef = (clip / (torch.sqrt(sq) + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(coef.view(n_agents, *([1] * (g.dim() - 1))))


# ---------------------------------------------------------------------------- learner
class BaselineLearner:
    """The learner side every baseline shares (see the module docstring).

    A subclass sets :attr:`networks` (checkpoint file name -> module; per-agent stacked
    networks whose file name is ``pursuer`` are split into one file per pursuer, like
    PEPCRL's) and implements :meth:`_build` and :meth:`update`."""

    uses_pn: ClassVar[bool] = False
    shared_files: ClassVar[tuple[str, ...]] = ()
    """Files holding one network set for all pursuers (e.g. 'actor', 'critic')."""

    def __init__(self, spec: BaselineSpec, map_enc: MapEncoding) -> None:
        if spec.dqn.decision == "lane":
            raise ConfigError("the baselines decide per junction or per step, not per lane")
        self.spec = spec
        self.cfg = spec.algo_cfg
        self.map = map_enc
        self.algo = spec.train.algo
        self.n = spec.n_pursuers
        self.m = spec.n_evaders
        self._pending = None
        seed = spec.train.seed
        self.feature_net = CognitionNet(
            n_lanes=map_enc.n_lanes, loc_dim=map_enc.loc_dim, n_evaders=spec.n_evaders,
            cfg=spec.cognition, generator=torch.Generator().manual_seed(_seed_for(seed, 1)),
        )  # fmt: skip
        self.feature_opt = torch.optim.Adam(self.feature_net.parameters(), lr=spec.cognition.lr)
        self.buffer = BaselineBuffer(
            self._capacity(),
            reward_scale=spec.pn.reward_scale,
            decision=spec.dqn.decision,
            step_gamma=spec.dqn.gamma if spec.dqn.discount == "step" else None,
        )
        self.rng = np.random.default_rng(_seed_for(seed, 5))
        self.torch_gen = torch.Generator().manual_seed(_seed_for(seed, 10))
        self.s_dim = local_state_dim(map_enc.loc_dim, spec.cognition.feature_dim)
        self.g_dim = global_state_dim(self.n, self.m, map_enc.loc_dim, spec.cognition.feature_dim)
        self.grad_steps = 0
        self.networks: dict[str, nn.Module] = {}
        self._build(torch.Generator().manual_seed(_seed_for(seed, 2)))
        self.policy: BaselinePolicy = self._make_policy()

    def _capacity(self) -> int:
        return self.spec.train.max_cap

    def _build(self, gen: torch.Generator) -> None:
        raise NotImplementedError

    def _make_policy(self) -> BaselinePolicy:
        raise NotImplementedError

    def update(self, epoch: int, *, epsilon: float = 0.0) -> BaselineUpdateRecord:
        """The off-policy update (DDPG, MADDPG): ``updates_per_epoch`` steps, each on a
        fresh uniform draw from every pursuer's own transitions; the per-step figures
        become the update record. Algorithms with another schedule override it. It calls
        the subclass's ``gradient_step(joint batch, bsz) -> {name: (N,) figures}``."""
        steps, bsz = self.spec.train.updates_per_epoch, self.spec.dqn.batch_size
        figures: dict[str, list[np.ndarray]] = {}
        chosen = []
        for _ in range(steps):
            pos, t = self.buffer.draw(self.rng, self.n, bsz)
            chosen.append(pos)
            rows = self.buffer.sample_rows(pos, t)
            for key, val in self.gradient_step(rows, bsz).items():  # type: ignore[attr-defined]
                figures.setdefault(key, []).append(val)
        self.policy.refresh()
        arrays = {k: np.stack(v) for k, v in figures.items()}
        return self.record(epoch, epsilon, np.concatenate(chosen, axis=1), arrays, steps)

    # -------------------------------------------------------------- exploration RNGs
    def explore_rngs(self, epoch: int = 0, episode: int = 0) -> list[np.random.Generator]:
        """One exploration RNG per pursuer for one episode (as PEPCRL's)."""
        return [
            np.random.default_rng(_seed_for(self.spec.train.seed, 6, n, epoch, episode))
            for n in range(self.n)
        ]

    # -------------------------------------------------------------- batch states
    def features(self, bv: np.ndarray, *, grad: bool) -> torch.Tensor:
        """(B, D): F of BV rows with the current feature network."""
        with torch.set_grad_enabled(grad):
            code = self.feature_net.rt_code(self.policy.rt_LL)
            return self.feature_net.feature(code, torch.from_numpy(bv.astype(np.float32)))

    def states(self, jb: JointBatch, *, next_state: bool, grad: bool) -> dict[str, torch.Tensor]:
        """Torch views of one side of a batch: 's' (B, N, S) every pursuer's local state,
        'g' (B, G) the global state, 'f' (B, D) F."""
        r = jb.rows
        if next_state:
            lp, le, bv, cap, tg, t = (r.next_loc_p, r.next_loc_e, r.next_bv, r.next_captured,
                                      r.next_targets, jb.t1)  # fmt: skip
        else:
            lp, le, bv, cap, tg, t = r.loc_p, r.loc_e, r.bv, r.captured, r.targets, jb.t0
        f = self.features(bv, grad=grad)
        lp_t = torch.from_numpy(np.ascontiguousarray(lp, np.float32))
        le_t = torch.from_numpy(np.ascontiguousarray(le, np.float32))
        t_t = torch.from_numpy(t)
        scale = self.cfg.time_scale
        with torch.set_grad_enabled(grad):
            s = local_states(t_t, lp_t, le_t, f, torch.from_numpy(tg.astype(np.int64)), scale)
            g = global_states(t_t, lp_t, le_t, torch.from_numpy(cap), f, scale)
        return {"s": s, "g": g, "f": f}

    def own(self, s_BNS: torch.Tensor, jb: JointBatch) -> torch.Tensor:
        """(B, S): each row's own pursuer's state."""
        return s_BNS[torch.arange(s_BNS.shape[0]), torch.from_numpy(jb.rows.agent)]

    def rewards(self, jb: JointBatch) -> torch.Tensor:
        """(B,): each row's reward, scaled by ``DQNConfig.reward_scale``."""
        return torch.from_numpy(jb.rows.reward) * self.spec.dqn.reward_scale

    def not_terminated(self, jb: JointBatch) -> torch.Tensor:
        return torch.from_numpy(~jb.rows.terminated).to(torch.float32)

    def discount(self, jb: JointBatch) -> torch.Tensor:
        """(B,) float32: what the bootstrap of each row is discounted by, γ^K for a K-step
        transition (``DQNConfig.discount = 'step'``) or γ ('decision')."""
        return discounts(self.spec.dqn.gamma, self.spec.dqn.discount, jb.t1 - jb.t0)

    # -------------------------------------------------------------- records
    def record(
        self,
        epoch: int,
        epsilon: float,
        chosen_pos_NK: np.ndarray,
        figures: dict[str, np.ndarray],
        steps: int,
    ) -> BaselineUpdateRecord:
        """The update's record; ``figures`` maps names to (steps, N) arrays: 'critic'
        (the TD/critic/value loss), optionally 'actor' and 'entropy', and any other."""
        ids = self.buffer.entry_ids()
        g = len(ids)
        agents = self.buffer.entry_agents()
        lengths = self.buffer.entry_lengths().astype(np.float64)
        probs = np.zeros((self.n, g))
        for n in range(self.n):
            own = agents == n
            probs[n, own] = lengths[own] / max(1.0, lengths[own].sum())
        zeros = np.zeros((max(1, steps), self.n), np.float32)
        critic = np.asarray(figures.get("critic", zeros), np.float32)
        mean = {k: np.asarray(v, np.float32).mean(0).astype(np.float32) for k, v in figures.items()}
        extra = {k: v for k, v in mean.items() if k not in ("critic", "actor", "entropy")}
        return BaselineUpdateRecord(
            epoch=epoch, algo=self.algo, beta=0.0, epsilon=float(epsilon), entry_ids=ids,
            entry_agents=agents, pn_scores=np.full((self.n, g), np.nan, np.float32),
            probabilities=probs, is_weights=np.ones((self.n, g)),
            chosen_ids=ids[chosen_pos_NK], dqn_loss=critic.mean(0).astype(np.float32),
            dqn_loss_first=critic[0], dqn_loss_last=critic[-1],
            td_abs_mean=mean.get("td_abs", np.zeros(self.n, np.float32)),
            target_loss=np.zeros(self.n, np.float32), gradient_steps=steps,
            actor_loss=mean.get("actor", np.zeros(self.n, np.float32)),
            entropy=mean.get("entropy", np.zeros(self.n, np.float32)), extra=extra,
        )  # fmt: skip

    def step_(self, loss: torch.Tensor, params: Sequence[nn.Parameter], opt: Any,
              *, features: bool, stacked: int = 1) -> None:  # fmt: skip
        """zero_grad, backward, clip (``DQNConfig.grad_clip``, per network of ``stacked``
        stacked ones) and step ``opt`` (and the feature network's optimizer when
        ``features``)."""
        opt.zero_grad(set_to_none=True)
        self.feature_opt.zero_grad(set_to_none=True)
        loss.backward()
        clip = self.spec.dqn.grad_clip
        if clip is not None:
            clip_stacked_(params, stacked, clip)
        opt.step()
        if features and self.spec.cognition.train_cognition:
            if clip is not None:
                nn.utils.clip_grad_norm_(self.feature_net.parameters(), clip)
            self.feature_opt.step()

    def policy_builder(self) -> Any:
        """A picklable zero-argument callable that rebuilds the current policy in another
        process (its weights copied now), for rollout workers."""
        return functools.partial(
            policy_from_weights,
            self.spec.to_dict(),
            self.map,
            {k: v.detach().clone() for k, v in self.feature_net.state_dict().items()},
            {name: {k: v.detach().clone() for k, v in net.state_dict().items()}
             for name, net in self.networks.items()},
        )  # fmt: skip

    # -------------------------------------------------------------- checkpoints
    def _per_agent_networks(self) -> dict[str, nn.Module]:
        """Networks stored per pursuer: those not in a shared file ('actor' holds
        'actor' and 'actor_target')."""
        shared = self.shared_files
        return {k: v for k, v in self.networks.items()
                if not any(k == f or k.startswith(f + "_") for f in shared)}  # fmt: skip

    def _meta(self, epoch: int, agent: str) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "epoch": int(epoch),
            "agent": agent,
            "spec": self.spec.to_dict(),
            "n_lanes": self.map.n_lanes,
        }

    def save_checkpoint(self, directory: Path, epoch: int) -> list[CheckpointEntry]:
        """``directory/epoch_<epoch>/``: ``cognition.ckpt`` (F's network and the map), one
        ``pursuer_<n>.ckpt`` per pursuer for per-agent networks, one file per shared one."""
        out_dir = Path(directory) / f"epoch_{epoch:05d}"
        entries: list[CheckpointEntry] = []
        per_agent = self._per_agent_networks()
        for n in range(self.n):
            if not per_agent:
                break
            name = f"pursuer_{n}"
            tensors: dict[str, Any] = {}
            for key, net in per_agent.items():
                tensors.update({f"{key}.{k}": v[n] for k, v in net.state_dict().items()})
            path = out_dir / f"{name}.ckpt"
            sha = write_state_file(path, tensors, self._meta(epoch, name))
            entries.append(CheckpointEntry(name, sha, path))
        for fname in self.shared_files:
            tensors = {}
            for key, net in self.networks.items():
                if key == fname or key.startswith(fname + "_"):
                    tensors.update({f"{key}.{k}": v for k, v in net.state_dict().items()})
            path = out_dir / f"{fname}.ckpt"
            entries.append(
                CheckpointEntry(
                    fname, write_state_file(path, tensors, self._meta(epoch, fname)), path
                )
            )
        entries.append(
            write_cognition_file(
                out_dir, self.feature_net.state_dict(), self.map.to_tensors(),
                self._meta(epoch, "cognition"),
            )
        )  # fmt: skip
        return entries

    def load_checkpoint(self, directory: Path) -> None:
        """Load the networks of one ``epoch_*`` folder written by :meth:`save_checkpoint`."""
        d = Path(directory)
        cog_t, meta = read_state_file(d / "cognition.ckpt")
        self.feature_net.load_state_dict(
            {k[4:]: v for k, v in cog_t.items() if k.startswith("net.")}
        )
        per_agent = self._per_agent_networks()
        states = {
            k: {n: t.clone() for n, t in v.state_dict().items()} for k, v in per_agent.items()
        }
        for n in range(self.n if per_agent else 0):
            path = d / f"pursuer_{n}.ckpt"
            if not path.is_file():
                raise CheckpointError(f"{d}: missing {path.name}")
            t, m = read_state_file(path)
            if m.get("epoch") != meta.get("epoch"):
                raise CheckpointError(
                    f"{path.name} is from epoch {m.get('epoch')}, not {meta.get('epoch')}"
                )
            for name, tensor in t.items():
                key, _, rest = name.partition(".")
                states[key][rest][n] = tensor
        for key, st in states.items():
            per_agent[key].load_state_dict(st)
        for fname in self.shared_files:
            path = d / f"{fname}.ckpt"
            if not path.is_file():
                raise CheckpointError(f"{d}: missing {path.name}")
            t, _ = read_state_file(path)
            for key, net in self.networks.items():
                if key == fname or key.startswith(fname + "_"):
                    net.load_state_dict({k[len(key) + 1 :]: v for k, v in t.items()
                                         if k.startswith(key + ".")})  # fmt: skip
        self.policy.refresh()


def policy_from_weights(
    spec: dict[str, Any],
    map_enc: MapEncoding,
    feature_state: dict[str, torch.Tensor],
    states: dict[str, dict[str, torch.Tensor]],
) -> BaselinePolicy:
    """A baseline's policy rebuilt from a spec, a map and its networks' weights
    (:meth:`BaselineLearner.policy_builder`)."""
    from pepcrl_tools.agents import registry

    learner = registry.make_learner(
        registry.spec_from_dict(spec), map_enc
    )
    learner.feature_net.load_state_dict(feature_state)
    for name, state in states.items():
        learner.networks[name].load_state_dict(state)
    learner.policy.refresh()
    return learner.policy


def seeded_init_all_(module: nn.Module, generator: torch.Generator) -> None:
    """Re-draw every parameter of ``module`` from ``generator``: matrices (and higher)
    U(-1/sqrt(fan_in), 1/sqrt(fan_in)) with fan_in their last axis, LayerNorm weights 1,
    vectors 0 (for modules with parameters outside Linear layers, e.g. attention)."""
    with torch.no_grad():
        for name, p in module.named_parameters():
            if p.dim() >= 2:
                bound = 1.0 / math.sqrt(max(1, p.shape[-1]))
                p.uniform_(-bound, bound, generator=generator)
            elif name.endswith("weight"):
                p.fill_(1.0)
            else:
                p.zero_()
