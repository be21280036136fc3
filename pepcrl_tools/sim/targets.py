"""Target rules: which evader each pursuer pursues.

:func:`nearest_targets` is the default: each pursuer pursues its nearest uncaptured
evader. It is used where nothing smarter assigns targets: the PettingZoo face (eq. 14
needs a target per pursuer), the random heuristic, and b-mvp (PEPCRL without the
attention module). :func:`cover_targets` assigns a team from a cost matrix so that every
evader gets a pursuer first; the greedy interceptor and pepcrl's ``cognition.target_rule
= 'cover'`` use it.
"""

from __future__ import annotations

import numpy as np

from pepcrl_tools.sim.types import NO_TARGET, StepFrame


def nearest_targets(frame: StepFrame) -> np.ndarray:
    """int64 (N,): each pursuer's nearest uncaptured evader by straight-line distance
    between front bumpers; -1 when every evader is captured. Ties go to the lower index."""
    free = ~np.asarray(frame.evader_captured, dtype=bool)
    n = len(frame.pursuer_lane)
    if not free.any():
        return np.full(n, NO_TARGET, dtype=np.int64)
    d = np.linalg.norm(
        np.asarray(frame.pursuer_xy, np.float64)[:, None, :]
        - np.asarray(frame.evader_xy, np.float64)[None, :, :],
        axis=2,
    )
    d[:, ~free] = np.inf
    return d.argmin(axis=1).astype(np.int64)


def cover_targets(cost_NM: np.ndarray) -> np.ndarray:
    """int64 (N,): a team assignment from costs (N, M), inf where pursuer n cannot or
    must not pursue evader m (a captured evader's column is all inf).

    While some live evader has no pursuer, the cheapest (pursuer, evader) pair among the
    unassigned pursuers and the uncovered evaders is fixed (the first on ties, in row-major
    order); the remaining pursuers take their cheapest live evader. So every live evader
    gets at least one pursuer while N >= M. -1 for every pursuer when no evader is live."""
    cost = np.asarray(cost_NM, dtype=np.float64)
    n, m = cost.shape
    targets = np.full(n, NO_TARGET, np.int64)
    alive = np.asarray(np.isfinite(cost).any(axis=0), dtype=bool)
    if not alive.any():
        return targets
    work = np.where(alive[None, :], cost, np.inf)
    uncovered = alive.copy()
    while uncovered.any() and (targets < 0).any():
        sub = work.copy()
        sub[targets >= 0, :] = np.inf
        sub[:, ~uncovered] = np.inf
        if not np.isfinite(sub).any():
            break
        i, j = np.unravel_index(int(np.argmin(sub)), sub.shape)
        targets[i] = j
        uncovered[j] = False
    free = targets < 0
    if free.any():
        fallback = np.where(np.isfinite(work), work, 1e18)
        targets[free] = fallback[free].argmin(axis=1)
    return targets
