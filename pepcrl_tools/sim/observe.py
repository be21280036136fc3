"""A world step's observation: the StepFrame built from libsumo's subscription results.

Split out of :mod:`pepcrl_tools.sim.world`.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING, Any

import libsumo._libsumo as _raw
import numpy as np
from libsumo import constants as tc

from pepcrl_tools.sim import reward
from pepcrl_tools.sim.capture import capture_matrix
from pepcrl_tools.sim.types import Capture, StepFrame

if TYPE_CHECKING:
    from pepcrl_tools.sim.world import PursuitWorld

_INT16_MAX = 32767


def target_distances(
    p_xy: list[list[float]], e_xy: list[list[float]], targets: list[int]
) -> list[float]:
    """Euclidean distance from each pursuer to the evader it targets. (Indexed, not a
    ``zip(strict=True)``: its keyword is parsed on every call of the per-step path.)"""
    if len(p_xy) != len(targets):
        raise ValueError(f"{len(p_xy)} pursuer positions for {len(targets)} targets")
    out = []
    for i, t in enumerate(targets):
        px, py = p_xy[i]
        ex, ey = e_xy[t]
        dx, dy = px - ex, py - ey
        out.append(math.sqrt(dx * dx + dy * dy))
    return out


def observe(
    w: PursuitWorld,
    res: dict[str, dict[int, Any]],
    *,
    actions: np.ndarray,
    targets: np.ndarray,
    rewards: np.ndarray,
    captures: tuple[Capture, ...],
    distance: np.ndarray | None = None,
) -> StepFrame:
    """The frame of the current SUMO state. ``rewards`` and ``distance`` (NaN by
    default) are placeholders where the caller replaces them before the frame leaves."""
    sc = w.scenario
    n = sc.n_pursuers
    prev = w._frame
    # per field, one flat list, pursuers then evaders; every float field goes into one
    # float32 array (pos, x y pairs, speed, angle, each V long but xy 2V) whose slices
    # are the frame's arrays: one array built instead of four
    lanes: list[int] = []
    pos: list[float] = []
    xy_flat: list[float] = []
    speed: list[float] = []
    angle: list[float] = []
    rows: list[tuple[float, float, float, float, float]] = []  # pos, x, y, speed, angle
    on_lane: list[int] = []  # the lanes the agents are on, taken off BV_t below
    lane_of, lane_edge, cur_edge = w._lane_of, w._lane_edge_list, w._cur_edge
    k_lane, k_lane_pos, k_xy, k_speed, k_angle = (
        tc.VAR_LANE_ID,
        tc.VAR_LANEPOSITION,
        tc.VAR_POSITION,
        tc.VAR_SPEED,
        tc.VAR_ANGLE,
    )
    for i, vid in enumerate(w._agent_ids):
        r = res.get(vid)
        lane_id = r[k_lane] if r is not None else ""
        if not lane_id:
            # captured, not yet departed, or teleporting: keep the last state, speed 0
            if prev is None:
                li = -1
                row = (0.0, 0.0, 0.0, 0.0, 0.0)
            else:
                li = int(w._last_lane[i])
                last = w._last_row[i]
                row = (last[0], last[1], last[2], 0.0, last[4])
        else:
            assert r is not None  # a lane id came from it
            li = lane_of.get(lane_id, -1)
            internal = lane_id[0] == ":"
            x, y = r[k_xy]
            lane_pos = 0.0 if internal else r[k_lane_pos]
            row = (lane_pos, x, y, r[k_speed], r[k_angle])
            if li >= 0:
                on_lane.append(li)
                edge = lane_edge[li]
                if edge != cur_edge[i]:
                    w._prev_edge[i] = cur_edge[i]
                    cur_edge[i] = edge
            w._on_internal[i] = internal
        lanes.append(li)
        rows.append(row)
        pos.append(row[0])
        xy_flat.append(row[1])
        xy_flat.append(row[2])
        speed.append(row[3])
        angle.append(row[4])
    w._last_lane = lanes
    w._last_row = rows
    v = len(lanes)
    lane = np.array(lanes, np.int32)
    floats = np.array(pos + xy_flat + speed + angle, np.float32)
    pos_a = floats[:v]
    xy = floats[v : 3 * v].reshape(-1, 2)
    speed_a = floats[3 * v : 4 * v]
    angle_a = floats[4 * v :]
    # BV_t: every vehicle on each lane, less the pursuers and evaders on it
    bv_all = w._bv_raw
    if on_lane:
        bv_all = bv_all - np.bincount(on_lane, minlength=len(bv_all))
    bv = np.minimum(np.maximum(bv_all, 0), _INT16_MAX).astype(np.int16)
    bg_xy = None
    if w.config.detail == "full":
        positions = map(_raw.vehicle_getPosition, w._bg_sorted)  # (see sim.background)
        xy_bg = itertools.chain.from_iterable(positions)
        pts = np.fromiter(xy_bg, np.float32, 2 * len(w._bg_sorted)).reshape(-1, 2)
        bg_xy = pts[pts[:, 0] > -1e9]  # drop vehicles still waiting for insertion
    return StepFrame(
        step=w._step,
        sim_time=float(w._step_time),
        pursuer_lane=lane[:n],
        pursuer_pos=pos_a[:n],
        pursuer_xy=xy[:n],
        pursuer_speed=speed_a[:n],
        pursuer_angle=angle_a[:n],
        pursuer_action=actions,
        pursuer_reward=rewards,
        pursuer_target=targets,
        pursuer_distance=np.full(n, np.nan, np.float32) if distance is None else distance,
        evader_lane=lane[n:],
        evader_pos=pos_a[n:],
        evader_xy=xy[n:],
        evader_speed=speed_a[n:],
        evader_angle=angle_a[n:],
        evader_captured=w._captured.copy(),
        bv=bv,
        background_xy=bg_xy,
        captures=captures,
    )


def score(
    w: PursuitWorld, frame: StepFrame, prev: StepFrame, tgt_list: list[int], captured: list[bool]
) -> tuple[tuple[Capture, ...], list[bool], np.ndarray, list[float]]:
    """Captures and eq. 14 rewards of the step that led from ``prev`` to ``frame``:
    (captures, captured now per evader, rewards, distance to each pursuer's target)."""
    c, sc = w.config, w.scenario
    # captures and rewards on the frames' float32 positions as Python floats: the
    # arrays are tiny, and the common no-capture case stays out of numpy
    p_prev, e_prev = w._xy_lists
    p_now, e_now = frame.pursuer_xy.tolist(), frame.evader_xy.tolist()
    w._xy_lists = (p_now, e_now)
    hit = capture_matrix(
        c.capture_rule,
        d_min=c.capture_distance if w._capture_override is None else w._capture_override,
        length=c.vehicle_length,
        p_prev=p_prev,
        p_ang_prev=prev.pursuer_angle,
        p_now=p_now,
        p_ang_now=frame.pursuer_angle,
        e_prev=e_prev,
        e_ang_prev=prev.evader_angle,
        e_now=e_now,
        e_ang_now=frame.evader_angle,
    )
    captured_now = [False] * sc.n_evaders
    capture_list: list[Capture] = []
    if np.count_nonzero(hit):  # (a plain C call: ndarray.any is a ufunc reduction)
        for m in range(sc.n_evaders):
            capturers = np.flatnonzero(hit[:, m]).tolist()
            if capturers and not captured[m]:
                captured_now[m] = True
                capture_list.append(Capture(step=w._step, evader=m, capturers=tuple(capturers)))
    captures = tuple(capture_list)
    # rewards (eq. 14)
    safe_t = [t if t > 0 else 0 for t in tgt_list]
    d_prev = target_distances(p_prev, e_prev, safe_t)
    d_now = target_distances(p_now, e_now, safe_t)
    rewards = np.array(
        reward.pursuit_rewards(
            step=w._step,
            targets=tgt_list,
            captured_now=captured_now,
            d_prev=d_prev,
            d_now=d_now,
            capture_reward=c.capture_reward,
            time_penalty=c.time_penalty,
            distance_gain=c.distance_gain,
        ),
        np.float32,
    )
    return captures, captured_now, rewards, d_now
