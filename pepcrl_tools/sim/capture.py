"""Capture rules: when is an evader within d_min of a pursuer?

Two rules, both pure numpy so they are tested without SUMO:

``point`` (the authors' rule)
    Euclidean distance between the two *front bumpers* at the sample instant.
    SUMO positions are front bumpers, and a follower keeps at least
    length + minGap = 7.5 m between them, so this rule can never capture from
    behind in the same lane; and at 1 s samples it misses most head-on passes
    (two cars closing at 25 m/s are within 5 m for a fraction of a second).

``swept`` (the default)
    Distance between the vehicle *bodies* (each the segment from its front
    bumper back ``length`` metres along its heading) at their closest approach
    while both move from the previous sample to the current one. Positions and
    headings are interpolated linearly between the samples and the minimum is
    taken over ``substeps + 1`` evenly spaced instants (both ends included).
    Lateral width is not subtracted, so a head-on pass in opposite lanes of a
    two-lane road (about 3.2 m apart) counts, as does a follower at standstill gap.
"""

from __future__ import annotations

import math

import numpy as np

from pepcrl_tools.sim.config import CaptureRule

Points = np.ndarray | list[list[float]]
"""(V, 2) positions: an array, or nested lists of floats."""


SWEPT_SUBSTEPS = 10
"""The swept rule's instants per step, less one (both ends are checked)."""


def heading_vectors(angle_deg: np.ndarray) -> np.ndarray:
    """Unit vectors (..., 2) of SUMO headings (degrees, 0 = north, clockwise)."""
    rad = np.deg2rad(np.asarray(angle_deg, dtype=np.float64))
    return np.stack([np.sin(rad), np.cos(rad)], axis=-1)


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p to segments ab; all (..., 2), broadcasting."""
    ab = b - a
    denom = np.einsum("...i,...i->...", ab, ab)
    t = np.einsum("...i,...i->...", p - a, ab) / np.where(denom > 0.0, denom, 1.0)
    t = np.clip(np.where(denom > 0.0, t, 0.0), 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.linalg.norm(p - closest, axis=-1)


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (
        b[..., 0] - o[..., 0]
    )


def segment_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """Minimum distance between segments a0a1 and b0b1 (arrays (..., 2), broadcasting)."""
    a0, a1, b0, b1 = np.broadcast_arrays(a0, a1, b0, b1)
    d = np.minimum.reduce(
        [
            _point_segment(a0, b0, b1),
            _point_segment(a1, b0, b1),
            _point_segment(b0, a0, a1),
            _point_segment(b1, a0, a1),
        ]
    )
    d1, d2 = _cross(b0, b1, a0), _cross(b0, b1, a1)
    d3, d4 = _cross(a0, a1, b0), _cross(a0, a1, b1)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
    return np.where(crossing, 0.0, d)


def body_distance_swept(
    p_prev: Points,
    p_ang_prev: np.ndarray,
    p_now: Points,
    p_ang_now: np.ndarray,
    e_prev: Points,
    e_ang_prev: np.ndarray,
    e_now: Points,
    e_ang_now: np.ndarray,
    *,
    length: float,
    substeps: int = SWEPT_SUBSTEPS,
) -> np.ndarray:
    """(N, M) closest body distance between N pursuers and M evaders over the interval."""
    tau = np.linspace(0.0, 1.0, substeps + 1)[:, None, None]  # (K, 1, 1)

    def track(x0: Points, a0: np.ndarray, x1: Points, a1: np.ndarray):
        x0 = np.asarray(x0, np.float64)[None]
        x1 = np.asarray(x1, np.float64)[None]
        front = x0 + tau * (x1 - x0)  # (K, V, 2)
        h = heading_vectors(a0)[None] * (1.0 - tau) + heading_vectors(a1)[None] * tau
        norm = np.linalg.norm(h, axis=-1, keepdims=True)
        h = h / np.where(norm > 1e-9, norm, 1.0)
        return front, front - length * h

    pf, pr = track(p_prev, p_ang_prev, p_now, p_ang_now)  # (K, N, 2)
    ef, er = track(e_prev, e_ang_prev, e_now, e_ang_now)  # (K, M, 2)
    d = segment_distance(pf[:, :, None], pr[:, :, None], ef[:, None, :], er[:, None, :])
    return d.min(axis=0)


def point_distance(p_now: Points, e_now: Points) -> np.ndarray:
    """(N, M) front-bumper distance at the sample."""
    diff = np.asarray(p_now, np.float64)[:, None, :] - np.asarray(e_now, np.float64)[None, :, :]
    return np.sqrt((diff * diff).sum(axis=-1))


def _rows(points: np.ndarray | list[list[float]]) -> list[list[float]]:
    """(V, 2) points as nested Python lists (lists are taken as they are)."""
    return points if isinstance(points, list) else np.asarray(points).tolist()


def _may_come_within(
    slack: float,
    p_now: list[list[float]],
    p_prev: list[list[float]],
    e_now: list[list[float]],
    e_prev: list[list[float]],
) -> bool:
    """Cheap reject for the swept rule: bodies cannot come within d_min during the interval
    if the front points are farther apart now than ``slack`` (d_min + both lengths) plus
    the distance each travelled. Plain Python on squared distances (with a micrometre of
    margin against rounding): for a handful of vehicles numpy's per-call cost dominates."""
    if len(e_now) != len(e_prev) or len(p_now) != len(p_prev):
        raise ValueError("positions now and before differ in count")
    e_reach = []
    for i, (ex, ey) in enumerate(e_now):  # (indexed: zip(strict=True) parses a keyword)
        qx, qy = e_prev[i]
        mx, my = ex - qx, ey - qy
        e_reach.append((ex, ey, math.sqrt(mx * mx + my * my)))
    slack += 1e-6
    for i, (px, py) in enumerate(p_now):
        qx, qy = p_prev[i]
        mx, my = px - qx, py - qy
        p_reach = slack + math.sqrt(mx * mx + my * my)
        for ex, ey, e_move in e_reach:
            dx, dy, reach = px - ex, py - ey, p_reach + e_move
            if dx * dx + dy * dy < reach * reach:
                return True
    return False


def _fronts_come_within(
    reach: float,
    p_now: list[list[float]],
    p_prev: list[list[float]],
    e_now: list[list[float]],
    e_prev: list[list[float]],
) -> bool:
    """Do the front points of some pursuer and evader, each moving on a straight line
    from its previous position to its current one over the same interval (as the swept
    rule interpolates them), come closer than ``reach``? The closest approach of the
    relative motion a + t b, t in [0, 1]."""
    r2 = reach * reach
    for i, (px1, py1) in enumerate(p_now):
        px0, py0 = p_prev[i]
        for j, (ex1, ey1) in enumerate(e_now):
            ex0, ey0 = e_prev[j]
            ax, ay = px0 - ex0, py0 - ey0
            bx, by = (px1 - px0) - (ex1 - ex0), (py1 - py0) - (ey1 - ey0)
            bb = bx * bx + by * by
            t = 0.0
            if bb > 0.0:
                t = min(1.0, max(0.0, -(ax * bx + ay * by) / bb))
            rx, ry = ax + t * bx, ay + t * by
            if rx * rx + ry * ry < r2:
                return True
    return False


def capture_possible(
    d_min: float,
    length: float,
    p_now: list[list[float]],
    p_prev: list[list[float]],
    e_now: list[list[float]],
    e_prev: list[list[float]],
) -> bool:
    """False only where no pursuer can be within ``d_min`` of an evader under either
    rule. ``point`` needs the fronts within d_min now; ``swept`` the bodies (each within
    ``length`` of its front) at some instant in between, so the fronts within d_min +
    both lengths then. Two tests, each with a micrometre of margin against rounding: the
    fronts now within that plus both distances travelled (cheap, and most steps it
    already says no), then the closest approach of the fronts' relative motion (only
    where the first says yes). A world step calls it before :func:`capture_matrix`,
    which then finds the same captures it would find alone."""
    slack = d_min + 2.0 * length
    if not _may_come_within(slack, p_now, p_prev, e_now, e_prev):
        return False
    return _fronts_come_within(slack + 1e-6, p_now, p_prev, e_now, e_prev)


def capture_matrix(
    rule: CaptureRule,
    *,
    d_min: float,
    length: float,
    p_prev: Points,
    p_ang_prev: np.ndarray,
    p_now: Points,
    p_ang_now: np.ndarray,
    e_prev: Points,
    e_ang_prev: np.ndarray,
    e_now: Points,
    e_ang_now: np.ndarray,
) -> np.ndarray:
    """bool (N, M): pursuer n is within d_min of evader m under ``rule``.

    Positions are (V, 2) arrays or nested lists of floats; headings are (V,) degrees."""
    if rule == "point":
        return point_distance(p_now, e_now) < d_min
    p_list, e_list = _rows(p_now), _rows(e_now)
    if not _may_come_within(d_min + 2.0 * length, p_list, _rows(p_prev), e_list, _rows(e_prev)):
        return np.zeros((len(p_list), len(e_list)), dtype=bool)
    d = body_distance_swept(
        p_prev, p_ang_prev, p_now, p_ang_now, e_prev, e_ang_prev, e_now, e_ang_now, length=length
    )
    return d < d_min
