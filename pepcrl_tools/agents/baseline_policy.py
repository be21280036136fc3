"""The baselines' states (local [t, loc_n, loc_target, F] and global), their batched
policy (:class:`BaselinePolicy`) and the sampling helpers it uses (Gumbel, ε-greedy)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from pepcrl_tools.agents.encoding import MapEncoding
from pepcrl_tools.agents.networks import N_ACTIONS, CognitionNet, FrozenCognition
from pepcrl_tools.agents.pepcrl import Decision
from pepcrl_tools.sim.targets import nearest_targets
from pepcrl_tools.sim.types import StepFrame


# ---------------------------------------------------------------------------- states
def local_states(
    t_B: torch.Tensor,
    loc_p_BNd: torch.Tensor,
    loc_e_BMd: torch.Tensor,
    f_BD: torch.Tensor,
    targets_BN: torch.Tensor,
    time_scale: float,
    route_BN3: torch.Tensor | None = None,
) -> torch.Tensor:
    """(B, N, S): s^n = [t / time_scale, loc_n, loc_target(n), F] (then pursuer n's route
    features toward its target, ``route_BN3``, when given); loc_target 0 with no target."""
    b, n, d = loc_p_BNd.shape
    safe_BN = targets_BN.clamp(min=0)
    loc_t_BNd = torch.gather(loc_e_BMd, 1, safe_BN[..., None].expand(b, n, d))
    loc_t_BNd = loc_t_BNd * (targets_BN >= 0)[..., None].to(loc_t_BNd.dtype)
    t_BN1 = (t_B.to(torch.float32) / time_scale)[:, None, None].expand(b, n, 1)
    parts = [t_BN1, loc_p_BNd, loc_t_BNd, f_BD[:, None, :].expand(b, n, -1)]
    return torch.cat(parts if route_BN3 is None else [*parts, route_BN3], dim=2)


def global_states(
    t_B: torch.Tensor,
    loc_p_BNd: torch.Tensor,
    loc_e_BMd: torch.Tensor,
    captured_BM: torch.Tensor,
    f_BD: torch.Tensor,
    time_scale: float,
    route_BN3: torch.Tensor | None = None,
) -> torch.Tensor:
    """(B, G): g = [t / time_scale, every loc_n, every evader's loc, captured, F] (then
    every pursuer's route features, ``route_BN3`` flattened, when given)."""
    b = loc_p_BNd.shape[0]
    parts = [
        (t_B.to(torch.float32) / time_scale)[:, None],
        loc_p_BNd.reshape(b, -1),
        loc_e_BMd.reshape(b, -1),
        captured_BM.to(torch.float32),
        f_BD,
    ]
    if route_BN3 is not None:
        parts.append(route_BN3.reshape(b, -1))
    return torch.cat(parts, dim=1)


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
    route: np.ndarray | None = None
    """(N, 3) or None: each pursuer's route features toward its target (the last three
    columns of ``states``), where the policy uses them."""

    def global_state(self, n: int, time_scale: float) -> np.ndarray:
        """(G,) float32: g of this frame."""
        parts: list[Any] = [
            [self.t / time_scale],
            self.loc[:n].ravel(),
            self.loc[n:].ravel(),
            self.captured.astype(np.float32),
            self.feature,
        ]
        if self.route is not None:
            parts.append(self.route.ravel())
        return np.concatenate(parts).astype(np.float32)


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
    otherwise (test and evaluation episodes).

    ``route``: the states end with the route features (``BaselineConfig.route_features``;
    the map must have a route table)."""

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
        route: bool = False,
    ) -> None:
        if route and map_enc.route is None:
            raise ValueError("route features need a map with a route table")
        self.map = map_enc
        self.route = route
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
        parts = [np.full((n, 1), t / self.time_scale, np.float32), loc[:n], loc_t,
                 np.broadcast_to(f_D, (n, f_D.shape[0]))]  # fmt: skip
        route = self.map.route_toward(lane_p, lane_e, tgt) if self.route else None
        if route is not None:
            parts.append(route)
        s_NS = np.concatenate(parts, axis=1).astype(np.float32)
        return Obs(t=t, loc=loc, feature=f_D, targets=tgt, states=s_NS,
                   captured=np.asarray(frame.evader_captured, bool), lane_p=lane_p,
                   lane_e=lane_e, route=route)  # fmt: skip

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
