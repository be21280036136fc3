"""Torch networks of PEPCRL-MVP: progression cognition (§IV-A), stacked per-agent DQNs
(§IV-B), and the state assembly s_t^n = [loc_n, loc_target, F, W_g^n].

Every parameter is initialised from an explicit ``torch.Generator`` so the same seed
gives the same bytes. Tensor names carry their shape: ``B`` batch, ``N`` pursuers,
``M`` evaders, ``L`` lanes, ``A`` actions, ``D`` feature, ``S`` state, ``P`` parameters.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import numpy as np
import torch
from torch import nn

from pepcrl_tools.agents.config import CognitionConfig
from pepcrl_tools.sim.targets import cover_targets

N_ACTIONS = 3


def seeded_init_(module: nn.Module, generator: torch.Generator) -> None:
    """Re-draw every parameter as U(-1/sqrt(fan_in), 1/sqrt(fan_in)) from ``generator``.

    Weights of ``Linear``/``Conv2d`` use their fan-in; a bias uses its layer's fan-in.
    """
    with torch.no_grad():
        for sub in module.modules():
            if isinstance(sub, (nn.Linear, nn.Conv2d)):
                fan_in = sub.weight[0].numel()
                bound = 1.0 / math.sqrt(max(1, fan_in))
                sub.weight.uniform_(-bound, bound, generator=generator)
                if sub.bias is not None:
                    sub.bias.uniform_(-bound, bound, generator=generator)


class CognitionNet(nn.Module):
    """Attention-based progression cognition: F from RT and BV_t, W_g from loc and F.

    * a CNN over RT (1 x L x L) -> adaptive pool -> code of RT;
    * FC over [code of RT, BV_t / bv_scale] -> F (D,);
    * per head i: W_i = Softmax(Q_i K_i^T / sqrt(d_K)) with Q = [loc_n, F] (N rows) and
      K = [loc_m, F] (M rows); W_g = ψ(Concat(W_1..W_h)), ψ linear from h·M to M.
    Captured evaders get no attention: their logits are masked before each softmax.
    """

    def __init__(
        self,
        *,
        n_lanes: int,
        loc_dim: int,
        n_evaders: int,
        cfg: CognitionConfig,
        generator: torch.Generator,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.n_lanes = n_lanes
        self.loc_dim = loc_dim
        self.n_evaders = n_evaders
        layers: list[nn.Module] = []
        c_in = 1
        for c_out in cfg.conv_channels:
            layers += [nn.Conv2d(c_in, c_out, kernel_size=3, stride=2, padding=1), nn.ReLU()]
            c_in = c_out
        layers.append(nn.AdaptiveAvgPool2d(cfg.conv_pool))
        self.conv = nn.Sequential(*layers)
        rt_code = c_in * cfg.conv_pool * cfg.conv_pool
        self.fc = nn.Sequential(
            nn.Linear(rt_code + n_lanes, cfg.feature_hidden),
            nn.ReLU(),
            nn.Linear(cfg.feature_hidden, cfg.feature_dim),
        )
        h, dk = cfg.n_heads, cfg.key_dim
        self.w_q = nn.Linear(loc_dim + cfg.feature_dim, h * dk)
        self.w_k = nn.Linear(loc_dim + cfg.feature_dim, h * dk)
        self.psi = nn.Linear(h * n_evaders, n_evaders)
        seeded_init_(self, generator)
        # λ of the route term (CognitionConfig.route_bias); absent at 0, as in old runs
        self.route_gain: nn.Parameter | None = None
        if cfg.route_bias > 0.0:
            self.route_gain = nn.Parameter(torch.tensor(float(cfg.route_bias)))

    def rt_code(self, rt_LL: torch.Tensor) -> torch.Tensor:
        """(C,): the CNN's code of RT (constant per map; callers may cache it)."""
        return self.conv(rt_LL[None, None]).flatten()

    def feature(self, rt_code_C: torch.Tensor, bv_BL: torch.Tensor) -> torch.Tensor:
        """(B, D): the urban traffic feature F."""
        x = torch.cat([rt_code_C.expand(bv_BL.shape[0], -1), bv_BL / self.cfg.bv_scale], dim=1)
        return self.fc(x)

    def attention(
        self,
        loc_p_BNd: torch.Tensor,
        loc_e_BMd: torch.Tensor,
        feature_BD: torch.Tensor,
        captured_BM: torch.Tensor,
        distance_BNM: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B, N, M): group attention W_g (ψ's raw output, minus λ·D when the route term
        is on and ``distance_BNM`` given; captured columns are 0)."""
        b, n, _ = loc_p_BNd.shape
        m = loc_e_BMd.shape[1]
        h, dk = self.cfg.n_heads, self.cfg.key_dim
        f_BND = feature_BD[:, None, :].expand(b, n, -1)
        f_BMD = feature_BD[:, None, :].expand(b, m, -1)
        q_BHNK = self.w_q(torch.cat([loc_p_BNd, f_BND], 2)).view(b, n, h, dk).transpose(1, 2)
        k_BHMK = self.w_k(torch.cat([loc_e_BMd, f_BMD], 2)).view(b, m, h, dk).transpose(1, 2)
        logits_BHNM = q_BHNK @ k_BHMK.transpose(2, 3) / math.sqrt(dk)
        any_captured = bool(captured_BM.any())
        if any_captured:
            free_B11M = ~captured_BM[:, None, None, :]
            logits_BHNM = logits_BHNM.masked_fill(~free_B11M, float("-inf"))
            # with every evader captured a row is all -inf: give it zeros instead of NaN
            any_free_B111 = free_B11M.any(dim=3, keepdim=True)
            logits_BHNM = torch.where(any_free_B111, logits_BHNM, torch.zeros_like(logits_BHNM))
        w_BHNM = torch.softmax(logits_BHNM, dim=3)
        concat_BNX = w_BHNM.permute(0, 2, 1, 3).reshape(b, n, h * m)
        w_g_BNM = self.psi(concat_BNX)
        if self.route_gain is not None and distance_BNM is not None:
            w_g_BNM = w_g_BNM - self.route_gain * distance_BNM
        if any_captured:
            w_g_BNM = w_g_BNM.masked_fill(captured_BM[:, None, :], 0.0)
        return w_g_BNM

    def frozen(self, rt_LL: torch.Tensor) -> FrozenCognition:
        """The single-frame inference form of this module at its current weights."""
        return FrozenCognition(self, rt_LL)


class FrozenCognition:
    """Per-step inference of :class:`CognitionNet` for one frame (no batch axis), in
    float32 numpy.

    The same function as ``feature()``/``attention()``, rearranged for a per-step call
    on arrays of a few dozen numbers, where a torch op's dispatch costs more than its
    arithmetic (numpy's is several times cheaper): everything that depends only on the
    weights and the map is folded once, when this object is built (RT's CNN code and
    the first FC bias become one vector; 1/sqrt(d_K) is folded into the query weights;
    the [loc, F] concatenations become a sum of two products; the query and key
    projections of pursuers and evaders become one product). Build a new one after
    every weight change. The result equals the batched torch path up to float rounding.
    """

    def __init__(self, net: CognitionNet, rt_LL: torch.Tensor) -> None:
        def np32(t: torch.Tensor) -> np.ndarray:
            return np.ascontiguousarray(t.detach().numpy(), dtype=np.float32)

        with torch.no_grad():
            code_C = net.rt_code(rt_LL)
            fc1, fc2 = cast(nn.Linear, net.fc[0]), cast(nn.Linear, net.fc[2])
            c = code_C.shape[0]
            w1 = fc1.weight
            self.h1_bias = np32(w1[:, :c] @ code_C + fc1.bias)
            self.w1_bv_T = np32((w1[:, c:] / net.cfg.bv_scale).T)
            self.w2_T = np32(fc2.weight.T)
            self.b2 = np32(fc2.bias)
            d = net.loc_dim
            h, dk = net.cfg.n_heads, net.cfg.key_dim
            scale = 1.0 / math.sqrt(dk)
            wq, wk = net.w_q.weight * scale, net.w_k.weight
            # [q | k] = loc @ [Wq_loc | Wk_loc] + (F @ [Wq_F | Wk_F] + [bq | bk])
            self.w_loc_T = np32(torch.cat([wq[:, :d], wk[:, :d]]).T)
            self.w_f_T = np32(torch.cat([wq[:, d:], wk[:, d:]]).T)
            self.b_qk = np32(torch.cat([net.w_q.bias * scale, net.w_k.bias]))
            self.psi_T = np32(net.psi.weight.T)
            self.psi_b = np32(net.psi.bias)
            gain = net.route_gain
            self.route_gain = None if gain is None else np.float32(gain.detach().item())
        self.n_heads, self.key_dim = h, dk

    def feature(self, bv_L: np.ndarray) -> np.ndarray:
        """float32 (D,): F for one frame (``bv_L`` float32)."""
        h = np.maximum(bv_L @ self.w1_bv_T + self.h1_bias, 0.0)
        return h @ self.w2_T + self.b2

    def attention(
        self,
        loc_Vd: np.ndarray,
        n: int,
        feature_D: np.ndarray,
        captured: np.ndarray,
        distance_NM: np.ndarray | None = None,
    ) -> np.ndarray:
        """float32 (N, M): W_g for one frame. ``loc_Vd`` stacks the N pursuers' loc over
        the M evaders'; ``captured`` is the frame's bool (M,) array; ``distance_NM`` the
        route term's D (see :meth:`CognitionNet.attention`)."""
        h, dk = self.n_heads, self.key_dim
        x = h * dk
        qk = loc_Vd @ self.w_loc_T + (feature_D @ self.w_f_T + self.b_qk)
        m = loc_Vd.shape[0] - n
        q_HNK = qk[:n, :x].reshape(n, h, dk).transpose(1, 0, 2)
        k_HKM = qk[n:, x:].reshape(m, h, dk).transpose(1, 2, 0)
        logits_HNM = q_HNK @ k_HKM
        any_captured = bool(captured.any())
        if any_captured:
            if bool(captured.all()):
                logits_HNM = np.zeros_like(logits_HNM)
            else:
                logits_HNM = np.where(captured, np.float32(-np.inf), logits_HNM)
        e = np.exp(logits_HNM - logits_HNM.max(axis=2, keepdims=True))
        w_NX = (e / e.sum(axis=2, keepdims=True)).transpose(1, 0, 2).reshape(n, h * m)
        w_g_NM = w_NX @ self.psi_T + self.psi_b
        if self.route_gain is not None and distance_NM is not None:
            w_g_NM = w_g_NM - self.route_gain * distance_NM
        if any_captured:
            w_g_NM = np.where(captured, np.float32(0.0), w_g_NM)
        return w_g_NM


def select_targets(
    w_g_NM: np.ndarray, captured_M: np.ndarray, rule: str = "argmax"
) -> np.ndarray:
    """int64 (N,): the targets read from W_g (``CognitionConfig.target_rule``); -1 when
    every evader is captured. 'argmax': each pursuer's largest W_g over uncaptured
    evaders (the first maximum on ties). 'cover': the team assignment of
    :func:`~pepcrl_tools.sim.targets.cover_targets` on the cost -W_g."""
    if rule == "cover":
        cost = -np.asarray(w_g_NM, dtype=np.float64)
        cost[:, np.asarray(captured_M, dtype=bool)] = np.inf
        return cover_targets(cost)
    if not captured_M.any():
        return w_g_NM.argmax(axis=1)
    if captured_M.all():
        return np.full(w_g_NM.shape[0], -1, np.int64)
    return np.where(captured_M[None, :], -np.inf, w_g_NM).argmax(axis=1)


def one_hot_attention(targets: np.ndarray, n_evaders: int) -> np.ndarray:
    """float32 (..., M): the b-mvp stand-in for W_g, a one-hot of each pursuer's target
    (all zeros for -1, no target); ``targets`` int (...)."""
    return (np.asarray(targets)[..., None] == np.arange(n_evaders)).astype(np.float32)


def assemble_states(
    loc_p_BNd: torch.Tensor,
    loc_e_BMd: torch.Tensor,
    feature_BD: torch.Tensor,
    w_g_BNM: torch.Tensor,
    targets_BN: torch.Tensor,
    route_BN3: torch.Tensor | None = None,
) -> torch.Tensor:
    """(B, N, S): s^n = [loc_n, loc_target(n), F, W_g^n] (then the route features, when
    given); loc_target is 0 with no target."""
    b, n, d = loc_p_BNd.shape
    safe_BN = targets_BN.clamp(min=0)
    loc_t_BNd = torch.gather(loc_e_BMd, 1, safe_BN[..., None].expand(b, n, d))
    loc_t_BNd = loc_t_BNd * (targets_BN >= 0)[..., None].to(loc_t_BNd.dtype)
    f_BND = feature_BD[:, None, :].expand(b, n, -1)
    parts = [loc_p_BNd, loc_t_BNd, f_BND, w_g_BNM]
    if route_BN3 is not None:
        parts.append(route_BN3)
    return torch.cat(parts, dim=2)


ROUTE_DIM = 3
"""Size of the route features (one road distance per turn)."""


def state_dim(loc_dim: int, feature_dim: int, n_evaders: int, *, route: bool = False) -> int:
    return 2 * loc_dim + feature_dim + n_evaders + (ROUTE_DIM if route else 0)


def stacked_mlp(
    layers: tuple[tuple[torch.Tensor, torch.Tensor], ...], x_NBS: torch.Tensor
) -> torch.Tensor:
    """N stacked MLPs in one pass: one ``baddbmm`` per layer, ReLU between layers."""
    h = x_NBS
    last = len(layers) - 1
    for i, (w, b) in enumerate(layers):
        h = torch.baddbmm(b, h, w)
        if i < last:
            h = torch.relu(h)
    return h


class StackedQNet(nn.Module):
    """N independent Q-networks (no parameter sharing) stored stacked, run in one call.

    Layer l of agent n is ``weight_l[n]`` (in, out) and ``bias_l[n]`` (out,). One
    ``baddbmm`` per layer evaluates all agents at once; :meth:`agent_module` gives
    agent n's network as a plain ``nn.Sequential`` with the same numbers.
    The Q head is linear (no softmax).
    """

    def __init__(
        self,
        *,
        n_agents: int,
        in_dim: int,
        hidden: tuple[int, ...],
        n_actions: int = N_ACTIONS,
        generator: torch.Generator,
    ) -> None:
        super().__init__()
        self.n_agents = n_agents
        self.sizes = (in_dim, *hidden, n_actions)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            bound = 1.0 / math.sqrt(fan_in)
            w = torch.empty(n_agents, fan_in, fan_out).uniform_(-bound, bound, generator=generator)
            bb = torch.empty(n_agents, 1, fan_out).uniform_(-bound, bound, generator=generator)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(bb))
        # plain references for the hot path (ParameterList indexing costs µs per layer);
        # load_state_dict copies in place, so these stay the registered parameters
        self._layers = tuple(zip(self.weights, self.biases, strict=True))

    def forward(self, x_NBS: torch.Tensor) -> torch.Tensor:
        """(N, B, S) -> (N, B, A) Q-values, agent n's rows through agent n's network."""
        return self.q_values(self._layers, x_NBS)

    def q_values(
        self, layers: tuple[tuple[torch.Tensor, torch.Tensor], ...], x_NBS: torch.Tensor
    ) -> torch.Tensor:
        """(N, B, S) -> (N, B, A) through ``layers`` (this network's, or
        :meth:`frozen_layers`, or one agent's slices of them)."""
        return stacked_mlp(layers, x_NBS)

    def frozen_layers(self) -> tuple[tuple[torch.Tensor, torch.Tensor], ...]:
        """The layers as detached tensors (they share storage with the parameters), for
        :func:`stacked_mlp` in inference with no autograd bookkeeping."""
        return tuple((w.detach(), b.detach()) for w, b in self._layers)

    @property
    def params_per_agent(self) -> int:
        return sum(p[0].numel() for p in self.parameters())

    def flat_params(self) -> torch.Tensor:
        """(N, P): each agent's parameters θ_n flattened (a detached copy)."""
        with torch.no_grad():
            return torch.cat([p.reshape(self.n_agents, -1) for p in self.parameters()], dim=1)

    def agent_module(self, n: int) -> nn.Sequential:
        """Agent n's network as a standalone ``nn.Sequential`` (copied weights)."""
        layers: list[nn.Module] = []
        last = len(self.weights) - 1
        with torch.no_grad():
            for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                lin = nn.Linear(w.shape[1], w.shape[2])
                lin.weight.copy_(w[n].T)
                lin.bias.copy_(b[n, 0])
                layers.append(lin)
                if i < last:
                    layers.append(nn.ReLU())
        return nn.Sequential(*layers)

    def agent_state(self, n: int) -> dict[str, torch.Tensor]:
        """Agent n's slice of every parameter, keyed like ``state_dict``."""
        return {k: v[n].detach().clone() for k, v in self.state_dict().items()}

    def load_agent_state(self, n: int, state: dict[str, torch.Tensor]) -> None:
        with torch.no_grad():
            own = self.state_dict()
            for k, v in state.items():
                own[k][n].copy_(v)


def route_head_inputs(x_NBS: torch.Tensor) -> torch.Tensor:
    """(N, B, S) states ending with the 3 route features -> (N, B·3, S + 1): for each
    turn a, [the state without the route features, route_a, one-hot(a)]."""
    n, b, s = x_NBS.shape
    common = x_NBS[..., None, : s - ROUTE_DIM].expand(n, b, N_ACTIONS, s - ROUTE_DIM)
    route = x_NBS[..., s - ROUTE_DIM :, None]
    turn = torch.eye(N_ACTIONS, dtype=x_NBS.dtype).expand(n, b, N_ACTIONS, N_ACTIONS)
    return torch.cat([common, route, turn], dim=3).reshape(n, b * N_ACTIONS, s + 1)


class RouteHeadQNet(StackedQNet):
    """``DQNConfig.route_head``: N stacked networks of one output, each run once per turn
    on :func:`route_head_inputs`; Q(s, a) = f_n([s without the route features, route_a,
    e_a]). ``in_dim`` is the state's size S (route features included)."""

    def __init__(
        self, *, n_agents: int, in_dim: int, hidden: tuple[int, ...], generator: torch.Generator
    ) -> None:
        super().__init__(
            n_agents=n_agents, in_dim=in_dim + 1, hidden=hidden, n_actions=1, generator=generator
        )

    def q_values(
        self, layers: tuple[tuple[torch.Tensor, torch.Tensor], ...], x_NBS: torch.Tensor
    ) -> torch.Tensor:
        n, b, _ = x_NBS.shape
        return stacked_mlp(layers, route_head_inputs(x_NBS)).view(n, b, N_ACTIONS)

    def agent_module(self, n: int) -> nn.Sequential:
        return nn.Sequential(_RouteHead(), super().agent_module(n), nn.Flatten(-2))


class _RouteHead(nn.Module):
    """(B, S) -> (B, 3, S + 1): :func:`route_head_inputs` for one agent's rows."""

    def forward(self, x_BS: torch.Tensor) -> torch.Tensor:
        return route_head_inputs(x_BS[None]).view(x_BS.shape[0], N_ACTIONS, -1)


@torch.no_grad()
def soft_update_(target: nn.Module, online: nn.Module, tau: float) -> None:
    """Eq. 19: θ' <- τθ + (1 - τ)θ' for every parameter."""
    for p_t, p_o in zip(target.parameters(), online.parameters(), strict=True):
        p_t.mul_(1.0 - tau).add_(p_o, alpha=tau)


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
