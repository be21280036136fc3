"""The paper's prioritized sampling as pure numpy functions (eq. 8, 9, 10 and Δr).

No torch here: these are the equations the tests check on hand-computed cases, and
the offline tools can call them on logged PN scores.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

ISNormalization = Literal["max", "mean"]


def minmax_priorities(scores: np.ndarray, zeta: float) -> np.ndarray:
    """Eq. 8: q_i = (Δr̂_i - min Δr̂) / (max Δr̂ - min Δr̂) + ζ over the last axis.

    Where max == min (every entry scored alike) the fraction is taken as 0, so every
    q_i is ζ and sampling is uniform; the authors' code divides 0 by 0 there.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.shape[-1] == 0:
        raise ValueError("minmax_priorities: no scores")
    if not np.all(np.isfinite(s)):
        raise ValueError("minmax_priorities: scores must be finite")
    lo = s.min(axis=-1, keepdims=True)
    span = s.max(axis=-1, keepdims=True) - lo
    safe = np.where(span > 0.0, span, 1.0)
    frac = np.where(span > 0.0, (s - lo) / safe, 0.0)
    return frac + zeta


def annealed_probabilities(q: np.ndarray, beta: float) -> np.ndarray:
    """Eq. 9: P(i) = q_i^β / Σ_j q_j^β over the last axis (β = 0 is uniform)."""
    qb = np.power(np.asarray(q, dtype=np.float64), beta)
    return qb / qb.sum(axis=-1, keepdims=True)


def anneal_beta(epoch: int, epochs: int, beta0: float) -> float:
    """β at an epoch: linear from β0 at epoch 0 to 1 at the last epoch (epochs - 1)."""
    if epochs <= 1:
        return 1.0
    frac = min(1.0, max(0.0, epoch / (epochs - 1)))
    return float(beta0 + frac * (1.0 - beta0))


def importance_weights(
    p: np.ndarray, capacity: int, lam: float, normalization: ISNormalization = "max"
) -> np.ndarray:
    """Eq. 10: ω_i = (capacity · P(i))^(-λ), normalised over the last axis.

    ``normalization`` 'max' divides by max_j ω_j (eq. 10 as in prioritized replay), so
    every weight is <= 1; 'mean' divides by the expected weight under P, Σ_j P(j) ω_j,
    so a sampled row's weight is 1 on average (a departure: with 'max', min-max
    priorities with a small ζ make the weights of nearly every row tiny once β nears 1).
    ``capacity`` is max_cap. Before G is full (``TrainConfig.learn_start``) it exceeds
    the entries held, but either normalisation divides the factor capacity^(-λ) out.
    """
    prob = np.asarray(p, dtype=np.float64)
    w = np.power(capacity * prob, -lam)
    if normalization == "mean":
        return w / (prob * w).sum(axis=-1, keepdims=True)
    return w / w.max(axis=-1, keepdims=True)


def reward_change(test_reward: np.ndarray, history: Sequence[np.ndarray], k: int) -> np.ndarray:
    """Δr_n = r_n - r̄_n: the test reward after an update minus the mean of the last k
    epochs' test rewards (fewer while fewer exist; zeros as the base with no history)."""
    r = np.asarray(test_reward, dtype=np.float64)
    recent = list(history)[-k:]
    if not recent:
        return r - 0.0
    base = np.mean(np.stack([np.asarray(h, dtype=np.float64) for h in recent]), axis=0)
    return r - base


def prioritized_sampling(
    scores: np.ndarray,
    *,
    beta: float,
    zeta: float,
    lam: float,
    capacity: int,
    normalization: ISNormalization = "max",
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 8 -> 9 -> 10 for one agent's scores over G: returns (P, ω)."""
    p = annealed_probabilities(minmax_priorities(scores, zeta), beta)
    return p, importance_weights(p, capacity, lam, normalization)
