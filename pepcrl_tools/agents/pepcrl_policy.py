"""PEPCRL-MVP's inference policy: cognition (or nearest targets) then N DQNs in one
call (:class:`PEPCRLPolicy`), and the :class:`Decision` it returns. It never touches
training state; ε-greedy draws come from RNGs the caller owns."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from pepcrl_tools.agents import registry
from pepcrl_tools.agents.config import (
    Algo,
    DecisionMode,
)
from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.networks import (
    N_ACTIONS,
    CognitionNet,
    FrozenCognition,
    StackedQNet,
    one_hot_attention,
    select_targets,
)
from pepcrl_tools.policy import Decision as BaseDecision
from pepcrl_tools.sim.targets import nearest_targets
from pepcrl_tools.sim.types import StepFrame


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
        target_rule: str = "argmax",
    ) -> None:
        self.map = map_enc
        self.decision = decision
        self.route = route
        self.target_rule = target_rule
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
        if registry.uses_attention(self.algo):
            dist = None
            if self.route:
                dist = self.map.route_distances(frame.pursuer_lane, frame.evader_lane)
            w_NM = cog.attention(loc, n, f_D, cap, dist)
            tgt = select_targets(w_NM, cap, self.target_rule)
        else:
            tgt = nearest_targets(frame)
            w_NM = one_hot_attention(tgt, self.n_evaders)
        loc_t = loc[n + np.maximum(tgt, 0)]
        if (tgt < 0).any():
            loc_t = loc_t * (tgt >= 0)[:, None].astype(np.float32)
        parts = [loc[:n], loc_t, np.broadcast_to(f_D, (n, f_D.shape[0])), w_NM]
        if self.route:
            parts.append(self.map.route_toward(frame.pursuer_lane, frame.evader_lane, tgt))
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
        q_NA = self.q_net.q_values(self._q_layers, s_NS[:, None, :])[:, 0, :]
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
