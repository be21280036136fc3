"""The prioritization network PN(E_i, θ_n; ϑ) -> Δr̂ (§III-B, eq. 6-7), kept cheap.

The paper's design is kept: the PN reads an experience and the agent's parameters.
It differs from the authors' in size only:

* E_i is encoded by a small MLP applied to each transition's features
  (:func:`~pepcrl_tools.agents.buffer.pn_transition_features`) and mean-pooled;
* θ_n (flattened, P values) goes through a fixed random projection (seeded, never
  trained, not stored: it is regenerated from ``proj_seed``) and a learned linear map;
* a head scores the pair from [e_E, e_θ, e_E * e_θ].

:meth:`PrioritizationNet.score` scores all of G for all agents in one call: the
experience codes are computed once and shared by every agent.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from pepcrl_tools.agents.config import PNConfig
from pepcrl_tools.agents.networks import seeded_init_


class PrioritizationNet(nn.Module):
    def __init__(
        self,
        *,
        transition_dim: int,
        n_params: int,
        cfg: PNConfig,
        generator: torch.Generator,
        proj_seed: int,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.transition_dim = transition_dim
        self.n_params = n_params
        self.proj_seed = proj_seed
        h, e = cfg.hidden, cfg.embed_dim
        self.exp_encoder = nn.Sequential(
            nn.Linear(transition_dim, h), nn.ReLU(), nn.Linear(h, e), nn.ReLU()
        )
        self.theta_encoder = nn.Sequential(nn.Linear(cfg.theta_proj_dim, e), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(3 * e, h), nn.ReLU(), nn.Linear(h, 1))
        seeded_init_(self, generator)
        g = torch.Generator().manual_seed(proj_seed)
        proj = torch.randn(n_params, cfg.theta_proj_dim, generator=g) / math.sqrt(n_params)
        self.theta_proj: torch.Tensor
        self.register_buffer("theta_proj", proj, persistent=False)

    def encode_experiences(
        self, feats_RF: torch.Tensor, seg_R: torch.Tensor, n_entries: int
    ) -> torch.Tensor:
        """(G, E): mean of the encoded transitions of each entry."""
        z_RE = self.exp_encoder(feats_RF)
        sums_GE = torch.zeros(n_entries, z_RE.shape[1], dtype=z_RE.dtype)
        sums_GE = sums_GE.index_add(0, seg_R, z_RE)
        counts_G = torch.bincount(seg_R, minlength=n_entries).clamp(min=1).to(z_RE.dtype)
        return sums_GE / counts_G[:, None]

    def encode_params(self, theta_NP: torch.Tensor) -> torch.Tensor:
        """(N, E): code of each agent's flattened parameters."""
        return self.theta_encoder(theta_NP @ self.theta_proj)

    def pair_scores(self, e_GE: torch.Tensor, t_NE: torch.Tensor) -> torch.Tensor:
        """(N, G): Δr̂ for every (agent, entry) pair."""
        n, g = t_NE.shape[0], e_GE.shape[0]
        a = e_GE[None].expand(n, g, -1)
        b = t_NE[:, None].expand(n, g, -1)
        return self.head(torch.cat([a, b, a * b], dim=2)).squeeze(2) / self.cfg.target_scale

    def score(
        self, feats_RF: torch.Tensor, seg_R: torch.Tensor, n_entries: int, theta_NP: torch.Tensor
    ) -> torch.Tensor:
        """(N, G): PN(E_i, θ_n) for every agent n and every entry i of G, one call."""
        return self.pair_scores(
            self.encode_experiences(feats_RF, seg_R, n_entries), self.encode_params(theta_NP)
        )

    @property
    def n_trainable(self) -> int:
        return sum(p.numel() for p in self.parameters())
