"""The default target rule: each pursuer pursues its nearest uncaptured evader.

Used where nothing smarter assigns targets: the PettingZoo face (eq. 14 needs a target
per pursuer), the random heuristic, and b-mvp (PEPCRL without the attention module).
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
