"""The offline PN trainer: fit PN(E, θ) ≈ Δr on logged (experience, parameters, Δr) triples.

A triple (:class:`~pepcrl_tools.agents.offline.PNTriple`) is one PN update of an online
training run, recovered by replaying its schedule: the experiences each agent's
personalized set drew, every agent's parameters θ_n before the update, and the reward
change Δr_n that followed. The trainer splits the triples into a training and a
held-out part (seeded, by whole update), takes Adam steps on eq. 7 over the training
part, and reports the held-out MSE of eq. 7 beside that of the trivial predictor: the
mean Δr of the training part for every pair.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from pepcrl_tools.agents.offline import PNTriple
from pepcrl_tools.agents.pn import PrioritizationNet

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class PNFitConfig:
    epochs: int = 50
    """Passes over the training triples (one Adam step per triple, as online)."""
    holdout: float = 0.25
    """Fraction of the triples held out (at least one when there are two or more)."""
    lr: float = 1e-3
    """Adam learning rate."""
    seed: int = 0
    """Seeds the split and the order of the steps."""


@dataclass(frozen=True, kw_only=True)
class PNFitResult:
    n_train: int
    """Triples (PN updates) trained on."""
    n_heldout: int
    pairs_heldout: int
    """(agent, chosen experience) pairs in the held-out triples."""
    heldout_mse: float
    """Eq. 7 on the held-out triples after fitting (NaN when none is held out)."""
    heldout_mse_before: float
    """The same before fitting (the PN as it came in)."""
    baseline_mse: float
    """Eq. 7 on the held-out triples of the constant predictor mean Δr (training part)."""
    train_mse: float
    """Eq. 7 on the training triples after fitting."""
    mean_delta_r: float


def _pair_errors(pn: PrioritizationNet, t: PNTriple) -> torch.Tensor:
    """(N, K): (PN(E_i, θ_n) - Δr_n) · target_scale for agent n's chosen experiences."""
    pred_NU = pn.score(
        torch.from_numpy(t.feats_RF),
        torch.from_numpy(t.seg_R),
        t.n_unique,
        torch.from_numpy(t.theta_NP),
    )
    pred_NK = pred_NU.gather(1, torch.from_numpy(t.pair_index_NK))
    delta_N = torch.from_numpy(t.delta_r.astype(np.float32))
    return (pred_NK - delta_N[:, None]) * pn.cfg.target_scale


def eq7_loss(pn: PrioritizationNet, t: PNTriple) -> torch.Tensor:
    """Eq. 7 of one triple: the mean over agents of the mean squared error per agent."""
    return _pair_errors(pn, t).pow(2).mean(dim=1).mean()


def mse(pn: PrioritizationNet, triples: Sequence[PNTriple]) -> float:
    """Eq. 7 averaged over ``triples`` (NaN for none)."""
    if not triples:
        return float("nan")
    with torch.no_grad():
        return float(np.mean([float(eq7_loss(pn, t)) for t in triples]))


def baseline_mse(triples: Sequence[PNTriple], value: float, scale: float) -> float:
    """Eq. 7 of the constant predictor ``value`` (every pair of a triple shares Δr_n)."""
    if not triples:
        return float("nan")
    return float(np.mean([np.mean(((value - t.delta_r) * scale) ** 2) for t in triples]))


def split(n: int, holdout: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(train, held-out) indices of ``n`` triples, seeded."""
    order = np.random.default_rng(seed).permutation(n)
    k = 0 if n < 2 else min(n - 1, max(1, round(n * holdout)))
    return np.sort(order[k:]), np.sort(order[:k])


def fit_pn(
    pn: PrioritizationNet, triples: Sequence[PNTriple], cfg: PNFitConfig | None = None
) -> PNFitResult:
    """Fit ``pn`` in place on the training part of ``triples``; see the module docstring."""
    cfg = cfg or PNFitConfig()
    if not triples:
        raise ValueError("fit_pn: no triples")
    tr_idx, ho_idx = split(len(triples), cfg.holdout, cfg.seed)
    train = [triples[i] for i in tr_idx]
    held = [triples[i] for i in ho_idx]
    mean_dr = float(np.mean([t.delta_r for t in train]))
    before = mse(pn, held)
    opt = torch.optim.Adam(pn.parameters(), lr=cfg.lr)
    rng = np.random.default_rng(cfg.seed + 1)
    for epoch in range(cfg.epochs):
        for i in rng.permutation(len(train)):
            opt.zero_grad(set_to_none=True)
            eq7_loss(pn, train[i]).backward()
            opt.step()
        if log.isEnabledFor(logging.DEBUG):
            log.debug("pn fit epoch %d: train %.6g held-out %.6g", epoch, mse(pn, train),
                      mse(pn, held))  # fmt: skip
    return PNFitResult(
        n_train=len(train),
        n_heldout=len(held),
        pairs_heldout=int(sum(t.pair_index_NK.size for t in held)),
        heldout_mse=mse(pn, held),
        heldout_mse_before=before,
        baseline_mse=baseline_mse(held, mean_dr, pn.cfg.target_scale),
        train_mse=mse(pn, train),
        mean_delta_r=mean_dr,
    )
