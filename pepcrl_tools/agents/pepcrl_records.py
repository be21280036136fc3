"""What one call of Algorithm 1 and one PN update leave behind, for the log:
:class:`UpdateRecord` and :class:`PNRecord` (and the PN step kept for the next epoch)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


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
