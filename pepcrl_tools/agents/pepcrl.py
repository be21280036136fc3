"""PEPCRL-MVP: the inference policy and the learner of Algorithm 1 (§III-C, §IV).

* :class:`PEPCRLPolicy` decides for all N pursuers in one batched call
  (``act(frame) -> Decision``); it never touches training state (ε-greedy draws come
  from RNGs the caller owns).
* :class:`PEPCRLLearner` owns the target networks, the optimizers, the PN and the
  global buffer G. :meth:`PEPCRLLearner.update` is Algorithm 1's loop over agents;
  :meth:`PEPCRLLearner.update_pn` is its last three lines (test reward -> Δr -> eq. 7).

The N agents' DQNs are independent networks stored stacked (:class:`StackedQNet`). Each
gradient step computes every agent's own IS-weighted loss on its own personalized
batch and sums them; the gradients of different agents touch disjoint slices, and
Adam acts elementwise, so this equals N separate Adam optimizers stepping in turn —
Algorithm 1's loop over n, run in one pass. The cognition module (shared by all
pursuers, as in §IV-A) receives the sum of the agents' gradients.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pepcrl_tools.agents.buffer import GlobalBuffer, TransitionBatch
from pepcrl_tools.agents.checkpoint import (
    CheckpointEntry,
    CheckpointError,
    read_state_file,
    write_cognition_file,
    write_state_file,
)
from pepcrl_tools.agents.config import (
    Algo,
    CognitionConfig,
    DecisionMode,
    DQNConfig,
    PNConfig,
    TrainConfig,
)
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.networks import (
    N_ACTIONS,
    ROUTE_DIM,
    CognitionNet,
    FrozenCognition,
    StackedQNet,
    assemble_states,
    one_hot_attention,
    select_targets,
    soft_update_,
    stacked_mlp,
    state_dim,
)
from pepcrl_tools.agents.pn import PrioritizationNet
from pepcrl_tools.agents.priorities import anneal_beta, prioritized_sampling
from pepcrl_tools.policy import Decision as BaseDecision
from pepcrl_tools.sim.targets import nearest_targets
from pepcrl_tools.sim.types import StepFrame

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = 1


# ---------------------------------------------------------------------------- records
@dataclass(kw_only=True)
class Decision(BaseDecision):
    """What the PEPCRL policy decided on one frame: the common :class:`~pepcrl_tools.policy.
    Decision` (actions, targets, Q-values (N, 3), W_g (N, M) — b-mvp: the one-hot of the
    nearest target — and F (D,)), plus how it explored."""

    explored: np.ndarray
    """bool (N,): the action was drawn at random by ε-greedy."""
    fresh: np.ndarray
    """bool (N,): a new decision was taken on this frame; only decision 'lane' holds
    actions (a pursuer decides on entering a lane and repeats that turn until the next)."""
    epsilon: float = 0.0
    """ε used for this decision (0 is greedy)."""


@dataclass(kw_only=True)
class UpdateRecord:
    """One call of Algorithm 1: everything a log needs about it (numpy only)."""

    epoch: int
    algo: str
    beta: float
    """β of eq. 9 at this epoch (annealed from β0 to 1)."""
    epsilon: float
    """ε of the exploration at this epoch."""
    entry_ids: np.ndarray
    """int64 (G,): ids of G's entries, in the column order of the arrays below."""
    entry_agents: np.ndarray
    """int64 (G,): the pursuer whose experience each entry is."""
    pn_scores: np.ndarray
    """float32 (N, G): PN(E_i, θ_n) for every agent and entry (NaN for a-mvp: no PN)."""
    probabilities: np.ndarray
    """float64 (N, G): P_n(i), eq. 9 (uniform for a-mvp)."""
    is_weights: np.ndarray
    """float64 (N, G): ω_n^i, eq. 10 (all 1 for a-mvp)."""
    chosen_ids: np.ndarray
    """int64 (N, K): entry ids of each agent's personalized set (drawn with replacement)."""
    dqn_loss: np.ndarray
    """float32 (N,): mean IS-weighted TD loss over this update's gradient steps."""
    dqn_loss_first: np.ndarray
    """float32 (N,): the loss at the first gradient step."""
    dqn_loss_last: np.ndarray
    """float32 (N,): the loss at the last gradient step."""
    td_abs_mean: np.ndarray
    """float32 (N,): mean |δ| over the update."""
    target_loss: np.ndarray
    """float32 (N,): mean W_g target-selection loss over the update (0: not trained)."""
    gradient_steps: int


@dataclass(kw_only=True)
class PNRecord:
    """One PN update (the end of Algorithm 1): targets and loss of eq. 7."""

    epoch: int
    test_reward: np.ndarray
    """float64 (N,): per-step average reward of the epoch's test episodes, r_n."""
    base_reward: np.ndarray
    """float64 (N,): mean test reward of the previous k epochs, r̄_n."""
    delta_r: np.ndarray
    """float64 (N,): Δr_n = r_n - r̄_n, the regression target."""
    chosen_ids: np.ndarray
    """int64 (N, K): the entries whose effect Δr_n measures (agent n's personalized set)."""
    predictions: np.ndarray
    """float32 (N, K): PN(E_i, θ_n) before the PN step (θ_n as it was before the update)."""
    loss: float
    """J(ϑ) of eq. 7 before the step."""
    loss_after: float
    """J(ϑ) after the PN's gradient steps."""


@dataclass
class _PendingPN:
    epoch: int
    theta_NP: torch.Tensor
    chosen_pos_NK: np.ndarray
    chosen_ids_NK: np.ndarray
    feats_RF: np.ndarray
    seg_R: np.ndarray
    n_unique: int
    pair_index_NK: np.ndarray


# ---------------------------------------------------------------------------- helpers
def _torch_obs(
    loc_p: np.ndarray, loc_e: np.ndarray, bv: np.ndarray, captured: np.ndarray
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    return (
        torch.from_numpy(np.ascontiguousarray(loc_p, dtype=np.float32)),
        torch.from_numpy(np.ascontiguousarray(loc_e, dtype=np.float32)),
        torch.from_numpy(np.ascontiguousarray(bv, dtype=np.float32)),
        torch.from_numpy(np.ascontiguousarray(captured, dtype=bool)),
    )


# ---------------------------------------------------------------------------- policy
class PEPCRLPolicy:
    """Inference for N pursuers: cognition (or nearest targets) then N DQNs in one call."""

    def __init__(
        self,
        *,
        map_enc: MapEncoding,
        n_pursuers: int,
        n_evaders: int,
        algo: Algo,
        cognition: CognitionNet,
        q_net: StackedQNet,
        decision: DecisionMode = "junction",
        route: bool = False,
    ) -> None:
        self.map = map_enc
        self.decision = decision
        self.route = route
        self.n_pursuers = n_pursuers
        self.n_evaders = n_evaders
        self.algo = algo
        self.cognition = cognition
        self.q_net = q_net
        self._rt_LL = torch.from_numpy(map_enc.rt)
        self._frozen: FrozenCognition | None = None
        self._q_layers: tuple[tuple[torch.Tensor, torch.Tensor], ...] | None = None
        self._singles: list[torch.nn.Module] | None = None
        self._held_lane: np.ndarray | None = None
        self._held_action: np.ndarray | None = None

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: forget held actions (frame 0 decides afresh anyway)."""
        del seed
        self._held_lane = None
        self._held_action = None

    def _fresh(self, frame: StepFrame) -> np.ndarray:
        """bool (N,): which pursuers decide on this frame (see :attr:`Decision.fresh`)."""
        lane = np.asarray(frame.pursuer_lane)
        if self.decision != "lane" or frame.step == 0 or self._held_lane is None:
            return np.ones(self.n_pursuers, dtype=bool)
        return lane != self._held_lane

    @property
    def rt_LL(self) -> torch.Tensor:
        return self._rt_LL

    def refresh(self) -> None:
        """Forget caches derived from the weights (call after every weight change)."""
        self._frozen = None
        self._q_layers = None
        self._singles = None

    def _frozen_cognition(self) -> FrozenCognition:
        if self._frozen is None:
            self._frozen = self.cognition.frozen(self._rt_LL)
        return self._frozen

    def observe(self, frame: StepFrame) -> tuple[np.ndarray, np.ndarray]:
        """(loc_p (N, d), loc_e (M, d)) of a frame."""
        loc = self._observe_all(frame)
        return loc[: self.n_pursuers], loc[self.n_pursuers :]

    def _observe_all(self, frame: StepFrame) -> np.ndarray:
        """(N + M, d): the pursuers' loc over the evaders', in one pass."""
        lanes = np.concatenate([frame.pursuer_lane, frame.evader_lane])
        return self.map.loc(lanes, np.concatenate([frame.pursuer_pos, frame.evader_pos]))

    def states(
        self, frame: StepFrame
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(states (N, S), targets (N,), W_g (N, M), F (D,)) for one frame.

        The cognition runs in numpy on frozen weights (:class:`FrozenCognition`) and the
        Q-networks on detached ones (:meth:`StackedQNet.frozen_layers`): per-step
        inference needs no ``no_grad`` context and builds no graph."""
        n = self.n_pursuers
        loc = self._observe_all(frame)
        bv = np.asarray(frame.bv, dtype=np.float32)
        cap = np.asarray(frame.evader_captured, dtype=bool)
        cog = self._frozen_cognition()
        f_D = cog.feature(bv)
        if self.algo == "b-mvp":
            tgt = nearest_targets(frame)
            w_NM = one_hot_attention(tgt, self.n_evaders)
        else:
            dist = None
            if self.route:
                lane_p = np.asarray(frame.pursuer_lane, dtype=np.int64)
                lane_e = np.asarray(frame.evader_lane, dtype=np.int64)
                dist = self.map.route_distances(lane_p, lane_e)
            w_NM = cog.attention(loc, n, f_D, cap, dist)
            tgt = select_targets(w_NM, cap)
        loc_t = loc[n + np.maximum(tgt, 0)]
        if (tgt < 0).any():
            loc_t = loc_t * (tgt >= 0)[:, None].astype(np.float32)
        parts = [loc[:n], loc_t, np.broadcast_to(f_D, (n, f_D.shape[0])), w_NM]
        if self.route:
            lane_e = np.asarray(frame.evader_lane, dtype=np.int64)
            lane_t = np.where(tgt >= 0, lane_e[np.maximum(tgt, 0)], -1)
            parts.append(self.map.route_features(np.asarray(frame.pursuer_lane), lane_t))
        s_NS = np.concatenate(parts, 1)
        return (
            torch.from_numpy(s_NS),
            torch.from_numpy(np.asarray(tgt, np.int64)),
            torch.from_numpy(w_NM),
            torch.from_numpy(f_D),
        )

    def act(
        self,
        frame: StepFrame,
        *,
        epsilon: float = 0.0,
        rngs: Sequence[np.random.Generator] | None = None,
    ) -> Decision:
        """Decide for all pursuers: one batched Q call; ε-greedy per agent from ``rngs``."""
        s_NS, tgt_N, w_NM, f_D = self.states(frame)
        if self._q_layers is None:
            self._q_layers = self.q_net.frozen_layers()
        q_NA = stacked_mlp(self._q_layers, s_NS[:, None, :])[:, 0, :]
        return self._decide(q_NA, tgt_N, w_NM, f_D, epsilon, rngs, frame)

    def act_per_agent(self, frame: StepFrame) -> Decision:
        """The same decision, one agent's network at a time (reference and benchmark)."""
        if self._singles is None:
            self._singles = [
                self.q_net.agent_module(n).requires_grad_(False) for n in range(self.n_pursuers)
            ]
        s_NS, tgt_N, w_NM, f_D = self.states(frame)
        q_NA = torch.stack([net(s_NS[n : n + 1])[0] for n, net in enumerate(self._singles)])
        return self._decide(q_NA, tgt_N, w_NM, f_D, 0.0, None, frame)

    def _decide(
        self,
        q_NA: torch.Tensor,
        tgt_N: torch.Tensor,
        w_NM: torch.Tensor,
        f_D: torch.Tensor,
        epsilon: float,
        rngs: Sequence[np.random.Generator] | None,
        frame: StepFrame,
    ) -> Decision:
        q = q_NA.numpy()
        actions = q.argmax(axis=1).astype(np.int64)
        explored = np.zeros(self.n_pursuers, dtype=bool)
        fresh = self._fresh(frame)
        if epsilon > 0.0:
            if rngs is None or len(rngs) != self.n_pursuers:
                raise ValueError("ε-greedy needs one RNG per pursuer")
            for n, rng in enumerate(rngs):
                if fresh[n] and rng.random() < epsilon:
                    explored[n] = True
                    actions[n] = int(rng.integers(N_ACTIONS))
        if not fresh.all():
            assert self._held_action is not None
            actions = np.where(fresh, actions, self._held_action)
        self._held_lane = np.array(frame.pursuer_lane, copy=True)
        self._held_action = actions.copy()
        return Decision(
            actions=actions,
            targets=tgt_N.numpy().astype(np.int64, copy=False),
            q_values=q,
            attention=w_NM.numpy(),
            feature=f_D.numpy(),
            explored=explored,
            fresh=fresh,
            epsilon=float(epsilon),
        )


# ---------------------------------------------------------------------------- learner
@dataclass(frozen=True, kw_only=True)
class LearnerSpec:
    """Everything that fixes the learner's shapes and settings (stored in checkpoints)."""

    n_pursuers: int
    n_evaders: int
    cognition: CognitionConfig = field(default_factory=CognitionConfig)
    dqn: DQNConfig = field(default_factory=DQNConfig)
    pn: PNConfig = field(default_factory=PNConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict[str, Any]:
        return {
            "n_pursuers": self.n_pursuers,
            "n_evaders": self.n_evaders,
            "cognition": self.cognition.to_dict(),
            "dqn": self.dqn.to_dict(),
            "pn": self.pn.to_dict(),
            "train": self.train.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LearnerSpec:
        return cls(
            n_pursuers=int(d["n_pursuers"]),
            n_evaders=int(d["n_evaders"]),
            cognition=CognitionConfig.from_dict(d["cognition"]),
            dqn=DQNConfig.from_dict(d["dqn"]),
            pn=PNConfig.from_dict(d["pn"]),
            train=TrainConfig.from_dict(d["train"]),
        )


def _seed_for(seed: int, *path: int) -> int:
    return int(np.random.SeedSequence([seed, *path]).generate_state(1, dtype=np.uint32)[0])


def uses_route(spec: LearnerSpec, map_enc: MapEncoding) -> bool:
    """The states carry the route features: asked for, and the map has a route table."""
    return bool(spec.dqn.route_features) and map_enc.route is not None


def build_networks(
    spec: LearnerSpec, map_enc: MapEncoding
) -> tuple[CognitionNet, StackedQNet, StackedQNet, PrioritizationNet]:
    """Fresh cognition, online and target Q-networks and PN, all from spec.train.seed."""
    seed = spec.train.seed
    cog = CognitionNet(
        n_lanes=map_enc.n_lanes,
        loc_dim=map_enc.loc_dim,
        n_evaders=spec.n_evaders,
        cfg=spec.cognition,
        generator=torch.Generator().manual_seed(_seed_for(seed, 1)),
    )
    s_dim = state_dim(
        map_enc.loc_dim,
        spec.cognition.feature_dim,
        spec.n_evaders,
        route=uses_route(spec, map_enc),
    )
    q = StackedQNet(
        n_agents=spec.n_pursuers,
        in_dim=s_dim,
        hidden=spec.dqn.hidden,
        generator=torch.Generator().manual_seed(_seed_for(seed, 2)),
    )
    q_target = StackedQNet(
        n_agents=spec.n_pursuers,
        in_dim=s_dim,
        hidden=spec.dqn.hidden,
        generator=torch.Generator().manual_seed(_seed_for(seed, 2)),
    )
    q_target.load_state_dict(q.state_dict())
    for p in q_target.parameters():
        p.requires_grad_(False)
    pn = PrioritizationNet(
        transition_dim=2 * map_enc.loc_dim + 5,
        n_params=q.params_per_agent,
        cfg=spec.pn,
        generator=torch.Generator().manual_seed(_seed_for(seed, 3)),
        proj_seed=_seed_for(seed, 4),
    )
    return cog, q, q_target, pn


class PEPCRLLearner:
    """Algorithm 1 for N DQN agents, with the PN, G, targets and optimizers."""

    def __init__(self, spec: LearnerSpec, map_enc: MapEncoding) -> None:
        self.spec = spec
        self.map = map_enc
        self.algo: Algo = spec.train.algo
        self.cognition, self.q_net, self.q_target, self.pn = build_networks(spec, map_enc)
        self.policy = PEPCRLPolicy(
            map_enc=map_enc,
            n_pursuers=spec.n_pursuers,
            n_evaders=spec.n_evaders,
            algo=self.algo,
            cognition=self.cognition,
            q_net=self.q_net,
            decision=spec.dqn.decision,
            route=uses_route(spec, map_enc),
        )
        self.q_opt = torch.optim.Adam(self.q_net.parameters(), lr=spec.dqn.lr)
        self.train_cognition = spec.cognition.train_cognition
        self.cog_opt = torch.optim.Adam(self.cognition.parameters(), lr=spec.cognition.lr)
        if not self.train_cognition:
            for p in self.cognition.parameters():
                p.requires_grad_(False)
        self.pn_opt = torch.optim.Adam(self.pn.parameters(), lr=spec.pn.lr)
        self.buffer = GlobalBuffer(
            spec.train.max_cap,
            reward_scale=spec.pn.reward_scale,
            decision=spec.dqn.decision,
            step_gamma=spec.dqn.gamma if spec.dqn.discount == "step" else None,
        )
        self.rng = np.random.default_rng(_seed_for(spec.train.seed, 5))
        self._pending: _PendingPN | None = None

    @property
    def uses_pn(self) -> bool:
        return self.algo != "a-mvp"

    # -------------------------------------------------------------- exploration RNGs
    def explore_rngs(self, epoch: int = 0, episode: int = 0) -> list[np.random.Generator]:
        """One ε-greedy RNG per agent for one episode, derived from the master seed, the
        epoch and the episode's index in it (so a resumed run explores exactly as an
        uninterrupted one)."""
        return [
            np.random.default_rng(_seed_for(self.spec.train.seed, 6, n, epoch, episode))
            for n in range(self.spec.n_pursuers)
        ]

    # ------------------------------------------------------------------- states
    def _batch_states(self, b: TransitionBatch, *, next_state: bool, grad: bool) -> torch.Tensor:
        """(R, S): s (or s') of each row's own agent, assembled with the current cognition."""
        return self._batch_cognition(b, next_state=next_state, grad=grad)[0]

    def _batch_cognition(
        self, b: TransitionBatch, *, next_state: bool, grad: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(s (R, S), W_g rows (R, M), evaders' loc (R, M, d), captured (R, M)) of each
        row's own agent, with the current cognition."""
        if next_state:
            arrays = (b.next_loc_p, b.next_loc_e, b.next_bv, b.next_captured)
            targets = b.next_targets
        else:
            arrays = (b.loc_p, b.loc_e, b.bv, b.captured)
            targets = b.targets
        lp, le, bv, cap = _torch_obs(*arrays)
        tgt_BN = torch.from_numpy(targets.astype(np.int64))
        with torch.set_grad_enabled(grad):
            code = self.cognition.rt_code(self.policy.rt_LL)
            f_BD = self.cognition.feature(code, bv)
            if self.algo == "b-mvp":
                w_BNM = torch.from_numpy(one_hot_attention(targets, self.spec.n_evaders))
            else:
                dist = None
                if self.policy.route:
                    dist = torch.from_numpy(
                        self.map.route_distances(
                            self.map.lanes_of(arrays[0]), self.map.lanes_of(arrays[1])
                        )
                    )
                w_BNM = self.cognition.attention(lp, le, f_BD, cap, dist)
            route = self._route_features(arrays[0], arrays[1], targets)
            s_BNS = assemble_states(lp, le, f_BD, w_BNM, tgt_BN, route)
            rows = torch.arange(s_BNS.shape[0])
            agent = torch.from_numpy(b.agent)
            return s_BNS[rows, agent], w_BNM[rows, agent], le, cap

    def _route_features(
        self, loc_p: np.ndarray, loc_e: np.ndarray, targets: np.ndarray
    ) -> torch.Tensor | None:
        """(B, N, 3) route features of stored rows (lanes read back from the loc codes),
        or None when the states carry none."""
        if not self.policy.route:
            return None
        lane_p = self.map.lanes_of(loc_p)
        lane_e = self.map.lanes_of(loc_e)
        tgt = np.asarray(targets, dtype=np.int64)
        lane_t = np.where(tgt >= 0, np.take_along_axis(lane_e, np.maximum(tgt, 0), 1), -1)
        return torch.from_numpy(self.map.route_features(lane_p, lane_t))

    def target_loss(
        self, s_RS: torch.Tensor, w_RM: torch.Tensor, loc_e_RMd: torch.Tensor, cap_RM: torch.Tensor
    ) -> torch.Tensor:
        """(N,): the W_g target-selection loss (a departure; the paper leaves W_g's training
        open). For each row, the target network values pursuing each live evader m,
        V_m = max_a Q'(s with loc_target = loc_m); the row of W_g, as logits over the live
        evaders, is trained by cross-entropy toward argmax_m V_m (``target_teacher``
        'value'), or toward the live evader nearest by road ('route': min over the turns
        of the route features toward m). Mean over each agent's rows (rows with no live
        evader count 0)."""
        n_agents = self.spec.n_pursuers
        r, m = w_RM.shape
        d = loc_e_RMd.shape[2]
        with torch.no_grad():
            s_RMS = s_RS.detach()[:, None, :].repeat(1, m, 1)
            s_RMS[:, :, d : 2 * d] = loc_e_RMd
            if self.policy.route:
                lane_R = self.map.lanes_of(s_RS.detach()[:, :d].numpy())
                lane_RM = self.map.lanes_of(loc_e_RMd.numpy())
                route_RM3 = self.map.route_features(np.repeat(lane_R[:, None], m, 1), lane_RM)
                s_RMS[:, :, -ROUTE_DIM:] = torch.from_numpy(route_RM3)
            if self.spec.cognition.target_teacher == "route" and self.policy.route:
                v_RM = -s_RMS[:, :, -ROUTE_DIM:].min(dim=2).values
            else:
                q_NXA = self.q_target(s_RMS.reshape(n_agents, (r // n_agents) * m, -1))
                v_RM = q_NXA.max(dim=2).values.reshape(r, m)
            v_RM = v_RM.masked_fill(cap_RM, float("-inf"))
            live_R = ~cap_RM.all(dim=1)
            best_R = v_RM.argmax(dim=1)
        logits_RM = w_RM.masked_fill(cap_RM, float("-inf"))
        logits_RM = torch.where(live_R[:, None], logits_RM, torch.zeros_like(logits_RM))
        ce_R = torch.nn.functional.cross_entropy(logits_RM, best_R, reduction="none")
        return (ce_R * live_R.to(ce_R.dtype)).view(n_agents, -1).mean(dim=1)

    def td_loss(
        self, batch: TransitionBatch, weights_NB: torch.Tensor, *, grad: bool = True
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-agent IS-weighted TD loss (eq. 16-18) on N stacked batches of B rows.

        Row block n (rows n·B .. n·B+B-1) of ``batch`` trains agent n. Returns
        (loss_N, δ_NB) with loss_n = mean_b ½ ω δ²: its gradient is -ω δ ∇Q (eq. 16);
        ``terminated`` rows do not bootstrap, truncated ones do. Rewards are scaled by
        ``DQNConfig.reward_scale``; γ applies once per transition (one decision).
        """
        loss_N, delta_NB, _ = self._losses(batch, weights_NB, grad=grad, targets=False)
        return loss_N, delta_NB

    def _losses(
        self, batch: TransitionBatch, weights_NB: torch.Tensor, *, grad: bool, targets: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """(TD loss (N,), δ (N, B), target-selection loss (N,) when ``targets``)."""
        n_agents = self.spec.n_pursuers
        bsz = weights_NB.shape[1]
        gamma = self.spec.dqn.gamma
        s, w_RM, le_RMd, cap_RM = self._batch_cognition(
            batch, next_state=False, grad=grad and self.train_cognition
        )
        with torch.no_grad():
            s_next = self._batch_states(batch, next_state=True, grad=False)
            q_next_NBA = self.q_target(s_next.view(n_agents, bsz, -1))
            not_term = torch.from_numpy(~batch.terminated).to(torch.float32).view(n_agents, bsz)
            reward = torch.from_numpy(batch.reward).view(n_agents, bsz) * self.spec.dqn.reward_scale
            if self.spec.dqn.discount == "step":
                steps = torch.from_numpy(batch.duration).view(n_agents, bsz).to(torch.float64)
                disc = torch.pow(torch.tensor(gamma, dtype=torch.float64), steps).to(torch.float32)
            else:
                disc = torch.full((n_agents, bsz), gamma)
            y_NB = reward + disc * not_term * q_next_NBA.max(dim=2).values
        with torch.set_grad_enabled(grad):
            q_NBA = self.q_net(s.view(n_agents, bsz, -1))
            act = torch.from_numpy(batch.action).view(n_agents, bsz, 1)
            q_sa_NB = q_NBA.gather(2, act).squeeze(2)
            delta_NB = y_NB - q_sa_NB
            loss_N = (0.5 * weights_NB * delta_NB.pow(2)).mean(dim=1)
            tgt_N = self.target_loss(s, w_RM, le_RMd, cap_RM) if targets else None
        return loss_N, delta_NB.detach(), tgt_N

    @property
    def trains_targets(self) -> bool:
        """W_g gets the target-selection loss (attention trained, weight > 0)."""
        return (
            self.algo != "b-mvp"
            and self.train_cognition
            and self.spec.cognition.target_loss_weight > 0.0
        )

    def _clip_per_agent(self) -> None:
        clip = self.spec.dqn.grad_clip
        if clip is None:
            return
        n = self.spec.n_pursuers
        grads = [p.grad for p in self.q_net.parameters() if p.grad is not None]
        sq_N = torch.stack([g.reshape(n, -1).pow(2).sum(1) for g in grads]).sum(0)
        coef_N = (clip / (torch.sqrt(sq_N) + 1e-6)).clamp(max=1.0)
        for g in grads:
            g.mul_(coef_N.view(n, *([1] * (g.dim() - 1))))

    def gradient_step(
        self, batch: TransitionBatch, weights_NB: torch.Tensor
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of every agent on its own rows; soft target update after (eq. 19).

        Returns the TD loss (N,), mean |δ| (N,) and the target-selection loss (N,)."""
        loss_N, delta_NB, tgt = self._losses(
            batch, weights_NB, grad=True, targets=self.trains_targets
        )
        total = loss_N.sum()
        tgt_N = torch.zeros_like(loss_N) if tgt is None else tgt
        if tgt is not None:
            total = total + self.spec.cognition.target_loss_weight * tgt.sum()
        self.q_opt.zero_grad(set_to_none=True)
        self.cog_opt.zero_grad(set_to_none=True)
        total.backward()
        self._clip_per_agent()
        self.q_opt.step()
        if self.train_cognition:
            if self.spec.dqn.grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(self.cognition.parameters(), self.spec.dqn.grad_clip)
            self.cog_opt.step()
        soft_update_(self.q_target, self.q_net, self.spec.dqn.tau)
        self.policy.refresh()
        return (
            loss_N.detach().numpy().astype(np.float32),
            delta_NB.abs().mean(1).numpy(),
            tgt_N.detach().numpy().astype(np.float32),
        )

    # ----------------------------------------------------------------- Algorithm 1
    def score_buffer(self) -> np.ndarray:
        """float32 (N, G): PN(E_i, θ_n) for every agent and every entry, one call."""
        feats, seg = self.buffer.pn_features()
        with torch.no_grad():
            scores = self.pn.score(
                torch.from_numpy(feats),
                torch.from_numpy(seg),
                len(self.buffer),
                self.q_net.flat_params(),
            )
        return scores.numpy().astype(np.float32)

    def update(self, epoch: int, *, epsilon: float = 0.0) -> UpdateRecord:
        """Algorithm 1 lines 1-7 for every agent; arms the PN update of lines 8-10."""
        spec = self.spec
        n_agents, g = spec.n_pursuers, len(self.buffer)
        if g == 0:
            raise RuntimeError("Algorithm 1 needs a non-empty G")
        k = spec.pn.personal_set_size
        beta = anneal_beta(epoch, spec.train.epochs, spec.pn.beta0)
        theta_NP = self.q_net.flat_params()
        # the entries each agent's personal set is drawn from (PNConfig.personal_pool)
        if spec.pn.personal_pool == "own":
            agents = self.buffer.entry_agents()
            pools = [np.flatnonzero(agents == n) for n in range(n_agents)]
            pools = [pool if pool.size else np.arange(g) for pool in pools]
        else:
            pools = [np.arange(g)] * n_agents
        scores = self.score_buffer() if self.uses_pn else np.full((n_agents, g), np.nan, np.float32)
        probs = np.zeros((n_agents, g))
        weights = np.zeros((n_agents, g))
        for n, pool in enumerate(pools):
            if self.uses_pn:
                probs[n, pool], weights[n, pool] = prioritized_sampling(
                    scores[n, pool],
                    beta=beta,
                    zeta=spec.pn.zeta,
                    lam=spec.pn.lam,
                    capacity=len(pool) if spec.pn.personal_pool == "own" else spec.train.max_cap,
                    normalization=spec.pn.is_normalization,
                )
            else:
                probs[n, pool], weights[n, pool] = 1.0 / len(pool), 1.0
        chosen_pos = np.stack(
            [self.rng.choice(g, size=k, replace=True, p=probs[n]) for n in range(n_agents)]
        )
        ids = self.buffer.entry_ids()
        lengths = self.buffer.entry_lengths()
        steps = spec.train.updates_per_epoch
        bsz = spec.dqn.batch_size
        losses = np.zeros((max(1, steps), n_agents), dtype=np.float32)
        tds = np.zeros((max(1, steps), n_agents), dtype=np.float32)
        tgt_losses = np.zeros((max(1, steps), n_agents), dtype=np.float32)
        for it in range(steps):
            pick = chosen_pos[
                np.arange(n_agents)[:, None], self.rng.integers(k, size=(n_agents, bsz))
            ]
            t = np.floor(self.rng.random((n_agents, bsz)) * lengths[pick]).astype(np.int64)
            batch = self.buffer.gather(pick.reshape(-1), t.reshape(-1))
            w_NB = torch.from_numpy(weights[np.arange(n_agents)[:, None], pick].astype(np.float32))
            losses[it], tds[it], tgt_losses[it] = self.gradient_step(batch, w_NB)
        if self.uses_pn:
            uniq, inv = np.unique(chosen_pos, return_inverse=True)
            feats, seg = self.buffer.pn_features_of(uniq)
            self._pending = _PendingPN(
                epoch=epoch,
                theta_NP=theta_NP,
                chosen_pos_NK=chosen_pos,
                chosen_ids_NK=ids[chosen_pos],
                feats_RF=feats,
                seg_R=seg,
                n_unique=len(uniq),
                pair_index_NK=inv.reshape(chosen_pos.shape),
            )
        return UpdateRecord(
            epoch=epoch,
            algo=self.algo,
            beta=beta,
            epsilon=float(epsilon),
            entry_ids=ids,
            entry_agents=self.buffer.entry_agents(),
            pn_scores=scores,
            probabilities=probs,
            is_weights=weights,
            chosen_ids=ids[chosen_pos],
            dqn_loss=losses.mean(0) if steps else losses[0],
            dqn_loss_first=losses[0],
            dqn_loss_last=losses[-1],
            td_abs_mean=tds.mean(0),
            target_loss=tgt_losses.mean(0),
            gradient_steps=steps,
        )

    def _pn_loss(self, p: _PendingPN, delta_N: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        scale = self.spec.pn.target_scale
        pred_NU = self.pn.score(
            torch.from_numpy(p.feats_RF), torch.from_numpy(p.seg_R), p.n_unique, p.theta_NP
        )
        pred_NK = pred_NU.gather(1, torch.from_numpy(p.pair_index_NK))
        err_NK = (pred_NK - delta_N[:, None]) * scale
        # eq. 7: (1/N) Σ_n [PN(E_i, θ_n) - Δr_n]², averaged over agent n's entries i
        return err_NK.pow(2).mean(dim=1).mean(), pred_NK

    def update_pn(
        self, test_reward: np.ndarray, base_reward: np.ndarray, *, steps: int = 1
    ) -> PNRecord | None:
        """Algorithm 1 lines 8-10: Δr_n = r_n - r̄_n, eq. 7, and ``steps`` PN steps.

        Returns None when no Algorithm 1 update is pending (nothing to attribute Δr to)
        or the algorithm has no PN.
        """
        p = self._pending
        if p is None or not self.uses_pn:
            return None
        self._pending = None
        delta = np.asarray(test_reward, np.float64) - np.asarray(base_reward, np.float64)
        delta_N = torch.from_numpy(delta.astype(np.float32))
        loss, pred = self._pn_loss(p, delta_N)
        first = float(loss.detach())
        pred_np = pred.detach().numpy().astype(np.float32)
        for i in range(steps):
            if i > 0:
                loss, _ = self._pn_loss(p, delta_N)
            self.pn_opt.zero_grad(set_to_none=True)
            loss.backward()
            self.pn_opt.step()
        with torch.no_grad():
            after, _ = self._pn_loss(p, delta_N)
        return PNRecord(
            epoch=p.epoch,
            test_reward=np.asarray(test_reward, np.float64),
            base_reward=np.asarray(base_reward, np.float64),
            delta_r=delta,
            chosen_ids=p.chosen_ids_NK,
            predictions=pred_np,
            loss=first,
            loss_after=float(after),
        )

    def policy_builder(self) -> Callable[[], PEPCRLPolicy]:
        """A picklable callable that rebuilds the current policy (its weights copied now)."""
        return functools.partial(
            policy_from_weights,
            self.spec.to_dict(),
            self.map,
            {k: v.detach().clone() for k, v in self.cognition.state_dict().items()},
            {k: v.detach().clone() for k, v in self.q_net.state_dict().items()},
        )

    # ----------------------------------------------------------------- checkpoints
    def _meta(self, epoch: int, agent: str) -> dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT,
            "epoch": int(epoch),
            "agent": agent,
            "spec": self.spec.to_dict(),
            "n_lanes": self.map.n_lanes,
        }

    def save_checkpoint(self, directory: Path, epoch: int) -> list[CheckpointEntry]:
        """Write ``directory/epoch_<epoch>/``: one file per pursuer, the cognition, the PN.

        A pursuer's file holds its online and target Q-network; the cognition file also
        holds the map (RT and lane lengths) so :func:`load_policy` needs nothing else.
        Returns ``(agent, sha256, path)`` per file; the hash is of the file's bytes.
        """
        out_dir = Path(directory) / f"epoch_{epoch:05d}"
        entries: list[CheckpointEntry] = []
        for n in range(self.spec.n_pursuers):
            name = f"pursuer_{n}"
            tensors: dict[str, Any] = {
                f"online.{k}": v for k, v in self.q_net.agent_state(n).items()
            }
            tensors.update({f"target.{k}": v for k, v in self.q_target.agent_state(n).items()})
            path = out_dir / f"{name}.ckpt"
            entries.append(
                CheckpointEntry(
                    name, write_state_file(path, tensors, self._meta(epoch, name)), path
                )
            )
        entries.append(
            write_cognition_file(
                out_dir, self.cognition.state_dict(), self.map.to_tensors(),
                self._meta(epoch, "cognition"),
            )
        )  # fmt: skip
        if self.uses_pn:
            path = out_dir / "pn.ckpt"
            pn_state = {f"net.{k}": v for k, v in self.pn.state_dict().items()}
            entries.append(
                CheckpointEntry(
                    "pn", write_state_file(path, pn_state, self._meta(epoch, "pn")), path
                )
            )
        return entries


def policy_from_weights(
    spec: dict[str, Any],
    map_enc: MapEncoding,
    cognition: dict[str, torch.Tensor],
    q_net: dict[str, torch.Tensor],
) -> PEPCRLPolicy:
    """A policy with given weights (what a rollout worker rebuilds each epoch)."""
    lspec = LearnerSpec.from_dict(spec)
    cog, q, _, _ = build_networks(lspec, map_enc)
    cog.load_state_dict(cognition)
    q.load_state_dict(q_net)
    cog.eval()
    return PEPCRLPolicy(
        map_enc=map_enc,
        n_pursuers=lspec.n_pursuers,
        n_evaders=lspec.n_evaders,
        algo=lspec.train.algo,
        cognition=cog,
        q_net=q,
        decision=lspec.dqn.decision,
        route=uses_route(lspec, map_enc),
    )


def load_policy(checkpoint_dir: Path) -> PEPCRLPolicy:
    """Rebuild a :class:`PEPCRLPolicy` from one checkpoint set (an ``epoch_*`` folder)."""
    d = Path(checkpoint_dir)
    cog_path = d / "cognition.ckpt"
    if not cog_path.is_file():
        raise CheckpointError(f"{d}: no cognition.ckpt (expected an epoch_* checkpoint folder)")
    cog_t, meta = read_state_file(cog_path)
    spec = LearnerSpec.from_dict(meta["spec"])
    map_enc = MapEncoding.from_tensors(cog_t)
    cog, q, _, _ = build_networks(spec, map_enc)
    cog.load_state_dict({k[4:]: v for k, v in cog_t.items() if k.startswith("net.")})
    for n in range(spec.n_pursuers):
        path = d / f"pursuer_{n}.ckpt"
        if not path.is_file():
            raise CheckpointError(f"{d}: missing {path.name}")
        t, m = read_state_file(path)
        if m.get("epoch") != meta.get("epoch"):
            raise CheckpointError(
                f"{path.name} is from epoch {m.get('epoch')}, not {meta.get('epoch')}"
            )
        q.load_agent_state(n, {k[7:]: v for k, v in t.items() if k.startswith("online.")})
    cog.eval()
    return PEPCRLPolicy(
        map_enc=map_enc,
        n_pursuers=spec.n_pursuers,
        n_evaders=spec.n_evaders,
        algo=spec.train.algo,
        cognition=cog,
        q_net=q,
        decision=spec.dqn.decision,
        route=uses_route(spec, map_enc),
    )
