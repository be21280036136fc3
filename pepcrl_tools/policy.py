"""What every policy returns for one step, and the protocol it follows.

A policy's :meth:`Policy.act` is inference only: it never changes training state
(learners own optimizers and targets). Heuristics need no torch; learning
policies add their Q-values, group attention W_g and traffic feature F, which
the recorder logs when present.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from pepcrl_tools.sim.types import StepFrame


@dataclass(kw_only=True)
class Decision:
    """One step's decision for all N pursuers."""

    actions: np.ndarray
    """int (N,): 0 left, 1 straight, 2 right at the end of the current lane."""
    targets: np.ndarray
    """int (N,): the evader each pursuer pursues (-1 none); eq. 14's group membership."""
    q_values: np.ndarray | None = None
    """float32 (N, 3) when the policy has Q-values."""
    attention: np.ndarray | None = None
    """float32 (N, M): group attention W_g when the policy has it."""
    feature: np.ndarray | None = None
    """float32 (D,): the traffic feature F when the policy has it."""
    action_probs: np.ndarray | None = None
    """float32 (N, 3): an actor's action probabilities (the baselines with an actor)."""
    values: np.ndarray | None = None
    """float32 (N,): a critic's value estimate of each pursuer's state (the baselines)."""

    def __iter__(self):  # allows ``actions, targets = policy.act(frame)``
        yield self.actions
        yield self.targets


class Policy(Protocol):
    name: str

    def reset(self, seed: int) -> None:
        """Start an episode; all the policy's randomness derives from ``seed``."""

    def act(self, frame: StepFrame) -> Decision:
        """Decide every pursuer's action and target from the current frame."""
        ...
