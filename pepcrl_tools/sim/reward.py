"""The pursuers' reward, paper eq. 14: the one function the world calls every step.

    r_t^n = V                                  if the group of n captured its target at t
            -c * t + sigma * (d_{t-1} - d_t)   otherwise

The *group* of an evader m at step t is every pursuer whose target at t is m, so
every member gets V when m is captured, whoever was closest. d is the Euclidean
front-bumper distance between pursuer n and its current target. When the target
changed at t, d_{t-1} is the distance to the *new* target at t-1, so switching is
neither rewarded nor punished by itself. (The authors' code starts d_{-1} at a
constant 100 m; here d_{t-1} is always the true distance.) A pursuer with no
target left gets only the time term.

Plain Python over a handful of pursuers: on the per-step path numpy's call overhead
costs more than the arithmetic (float64 throughout; the world stores float32).
"""

from __future__ import annotations

from collections.abc import Sequence


def pursuit_rewards(
    *,
    step: int,
    targets: Sequence[int],
    captured_now: Sequence[bool],
    d_prev: Sequence[float],
    d_now: Sequence[float],
    capture_reward: float,
    time_penalty: float,
    distance_gain: float,
) -> list[float]:
    """r_t^n for every pursuer n at step ``step``.

    ``targets`` (N,) evader index or -1; ``captured_now`` (M,) evaders captured in this
    step; ``d_prev``/``d_now`` (N,) distances to each pursuer's target (ignored where
    the target is -1).
    """
    dense = -float(time_penalty) * float(step)
    capture, gain = float(capture_reward), float(distance_gain)
    out = []
    for t, dp, dn in zip(targets, d_prev, d_now, strict=True):
        t = int(t)
        if t < 0:
            out.append(dense)
        elif captured_now[t]:
            out.append(capture)
        else:
            out.append(dense + gain * (float(dp) - float(dn)))
    return out
