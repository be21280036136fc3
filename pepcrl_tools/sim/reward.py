"""The pursuers' reward, paper eq. 14.

    r_t^n = V                                  if the group of n captured its target at t
            -c * t + sigma * (d_{t-1} - d_t)   otherwise

The *group* of an evader m at step t is every pursuer whose target at t is m, so
every member gets V when m is captured, whoever was closest. d is the Euclidean
front-bumper distance between pursuer n and its current target. When the target
changed at t, d_{t-1} is the distance to the *new* target at t-1, so switching is
neither rewarded nor punished by itself. (The authors' code starts d_{-1} at a
constant 100 m; here d_{t-1} is always the true distance.) A pursuer with no
target left gets only the time term.
"""

from __future__ import annotations

import numpy as np


def pursuit_rewards(
    *,
    step: int,
    targets: np.ndarray,
    captured_now: np.ndarray,
    d_prev: np.ndarray,
    d_now: np.ndarray,
    capture_reward: float,
    time_penalty: float,
    distance_gain: float,
) -> np.ndarray:
    """float32 (N,) rewards for one step.

    ``targets`` int (N,) evader index or -1; ``captured_now`` bool (M,) evaders captured
    in this step; ``d_prev``/``d_now`` (N,) distances to each pursuer's target (ignored
    where the target is -1).
    """
    targets = np.asarray(targets, dtype=np.int64)
    has_target = targets >= 0
    dense = -time_penalty * float(step) + distance_gain * np.where(
        has_target, np.asarray(d_prev, np.float64) - np.asarray(d_now, np.float64), 0.0
    )
    captured_now = np.asarray(captured_now, dtype=bool)
    won = (
        has_target & captured_now[np.clip(targets, 0, None)]
        if captured_now.size
        else has_target & False
    )
    return np.where(won, capture_reward, dense).astype(np.float32)
