"""A world step's observation: the StepFrame built from the agents' getter reads.

Split out of :mod:`pepcrl_tools.sim.world`.
"""

from __future__ import annotations

import itertools
import math
from typing import TYPE_CHECKING

import libsumo
import libsumo._libsumo as _raw
import numpy as np

from pepcrl_tools.sim import reward
from pepcrl_tools.sim.capture import SWEPT_SUBSTEPS, capture_matrix, capture_possible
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


AgentReads = tuple[list[int], list[int], np.ndarray, np.ndarray | None]
"""Each agent's lane index (-1: not a counted lane; -2: SUMO has it on no lane, because
it has not departed, is teleporting or is gone), whether that lane is junction-internal,
its float32 fields in the frame's layout: lane positions (V; 0 on an internal lane),
x y pairs (2V), speeds (V), angles (V); zeros for an agent on no lane; and BV_t (int16)
where the compiled reads computed it (None: :func:`observe` does)."""

# the agents' getters, on libsumo's compiled module (see sim.background)
_lane_id = _raw.vehicle_getLaneID
_lane_position = _raw.vehicle_getLanePosition
_position = _raw.vehicle_getPosition
_speed = _raw.vehicle_getSpeed
_angle = _raw.vehicle_getAngle


def read_agents(w: PursuitWorld) -> AgentReads:
    """The pursuers' and evaders' state now: five getters per agent (lane, lane position,
    position, speed, angle), in one compiled loop where :mod:`~pepcrl_tools.sim.fastpath`
    is on, else through libsumo's bindings; the same values either way."""
    if w._fast is not None:
        got = w._fast.agents()
        if got is not None:
            return got
    lane_of = w._lane_of
    lanes: list[int] = []
    internal: list[int] = []
    pos: list[float] = []
    xy: list[float] = []
    speed: list[float] = []
    angle: list[float] = []
    for vid in w._agent_ids:
        try:
            lane_id = _lane_id(vid)
        except libsumo.TraCIException:
            lane_id = ""
        if not lane_id:
            lanes.append(-2)
            internal.append(0)
            pos.append(0.0)
            xy += (0.0, 0.0)
            speed.append(0.0)
            angle.append(0.0)
            continue
        inside = lane_id[0] == ":"
        lanes.append(lane_of.get(lane_id, -1))
        internal.append(1 if inside else 0)
        xy += _position(vid)
        pos.append(0.0 if inside else _lane_position(vid))
        speed.append(_speed(vid))
        angle.append(_angle(vid))
    return lanes, internal, np.array(pos + xy + speed + angle, np.float32), None


def observe(
    w: PursuitWorld,
    agents: AgentReads,
    *,
    actions: np.ndarray,
    targets: np.ndarray,
    rewards: np.ndarray,
    captures: tuple[Capture, ...],
    distance: np.ndarray | None = None,
) -> StepFrame:
    """The frame of the current SUMO state, from the agents' reads (:func:`read_agents`).
    ``rewards`` and ``distance`` (NaN by default) are placeholders where the caller
    replaces them before the frame leaves."""
    sc = w.scenario
    n = sc.n_pursuers
    prev = w._frame
    lanes, internal, floats, bv = agents
    v = len(lanes)
    fast = w._fast if bv is not None else None  # (BV_t comes with the compiled reads)
    # agents on a lane: their edge, and the lanes taken off BV_t below
    on_lane: list[int] = []
    if fast is not None:  # the same loop, compiled
        missing = fast.track_edges(w._cur_edge, w._prev_edge, w._on_internal)
    else:
        lane_edge, cur_edge, on_internal = w._lane_edge_list, w._cur_edge, w._on_internal
        missing = False
        for i in range(v):
            li = lanes[i]
            if li == -2:
                missing = True
                continue
            on_internal[i] = internal[i] == 1
            if li >= 0:
                on_lane.append(li)
                edge = lane_edge[li]
                if edge != cur_edge[i]:
                    w._prev_edge[i] = cur_edge[i]
                    cur_edge[i] = edge
    if missing:
        # captured, not yet departed, or teleporting: the last state, at speed 0
        lanes = list(lanes)
        last, last_lane = w._last_floats, w._last_lane
        for i in range(v):
            if lanes[i] != -2:
                continue
            if prev is None:
                lanes[i] = -1
                continue
            lanes[i] = last_lane[i]
            for j in (i, v + 2 * i, v + 2 * i + 1, 4 * v + i):
                floats[j] = last[j]
            floats[3 * v + i] = 0.0
        if w._fast is not None:
            w._fast.keep(floats)
    w._last_lane = lanes
    w._last_floats = floats.copy()  # the world's own (a consumer may change a frame's)
    lane = fast.lanes() if fast is not None and not missing else np.array(lanes, np.int32)
    m2 = v + 2 * n  # where the evaders' x y pairs begin
    # BV_t: every vehicle on each lane, less the pursuers and evaders on it
    if bv is None:
        bv_all = w._bv_raw
        if on_lane:
            bv_all = bv_all - np.bincount(on_lane, minlength=len(bv_all))
        bv = np.minimum(np.maximum(bv_all, 0), _INT16_MAX).astype(np.int16)
    bg_xy = background_xy(w)
    return StepFrame(
        step=w._step,
        sim_time=float(w._step_time),
        pursuer_lane=lane[:n],
        pursuer_pos=floats[:n],
        pursuer_xy=floats[v:m2].reshape(n, 2),
        pursuer_speed=floats[3 * v : 3 * v + n],
        pursuer_angle=floats[4 * v : 4 * v + n],
        pursuer_action=actions,
        pursuer_reward=rewards,
        pursuer_target=targets,
        pursuer_distance=np.full(n, np.nan, np.float32) if distance is None else distance,
        evader_lane=lane[n:],
        evader_pos=floats[n:v],
        evader_xy=floats[m2 : 3 * v].reshape(v - n, 2),
        evader_speed=floats[3 * v + n : 4 * v],
        evader_angle=floats[4 * v + n :],
        evader_captured=w._captured.copy(),
        bv=bv,
        background_xy=bg_xy,
        captures=captures,
    )


def background_xy(w: PursuitWorld) -> np.ndarray | None:
    """At detail ``full``, the (B', 2) float32 positions of the background vehicles on
    the road, in ID order (those still waiting for insertion left out); else None."""
    if w.config.detail != "full":
        return None
    pts = w._fast.positions() if w._fast is not None else None
    if pts is not None:
        return pts.copy()  # (the compiled read leaves out those not yet inserted)
    positions = map(_raw.vehicle_getPosition, w._bg_sorted)  # (see sim.background)
    xy_bg = itertools.chain.from_iterable(positions)
    pts = np.fromiter(xy_bg, np.float32, 2 * len(w._bg_sorted)).reshape(-1, 2)
    return pts[pts[:, 0] > -1e9]  # drop vehicles still waiting for insertion


def score(
    w: PursuitWorld, frame: StepFrame, prev: StepFrame, tgt_list: list[int], captured: list[bool]
) -> tuple[tuple[Capture, ...], list[bool], np.ndarray, list[float]]:
    """Captures and eq. 14 rewards of the step that led from ``prev`` to ``frame``:
    (captures, captured now per evader, rewards, distance to each pursuer's target)."""
    c, sc = w.config, w.scenario
    fast = w._fast
    d_min = c.capture_distance if w._capture_override is None else w._capture_override
    captured_now = [False] * sc.n_evaders
    capture_list: list[Capture] = []
    # captures and rewards on the frames' float32 positions as Python floats: the
    # arrays are tiny, and the common no-capture case stays out of numpy; most steps
    # nobody is near enough to capture, and the cheap test says so
    if fast is not None:  # (the world's copies of the last two reads' positions)
        slack = d_min + 2.0 * c.vehicle_length
        possible = fast.may_capture(sc.n_pursuers, sc.n_evaders, slack) and fast.near_capture(
            sc.n_pursuers, c.capture_rule, d_min, c.vehicle_length, SWEPT_SUBSTEPS, captured
        )  # (an evader captured before counts no more: the loop below skips it too)
        if possible:
            p_now, e_now = fast.xy_lists(sc.n_pursuers)
            p_prev, e_prev = fast.xy_lists(sc.n_pursuers, before=True)
    else:
        p_prev, e_prev = w._xy_lists
        p_now, e_now = frame.pursuer_xy.tolist(), frame.evader_xy.tolist()
        w._xy_lists = (p_now, e_now)
        possible = capture_possible(d_min, c.vehicle_length, p_now, p_prev, e_now, e_prev)
    if possible:
        hit = capture_matrix(
            c.capture_rule,
            d_min=d_min,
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
        if np.count_nonzero(hit):  # (a plain C call: ndarray.any is a ufunc reduction)
            for m in range(sc.n_evaders):
                capturers = np.flatnonzero(hit[:, m]).tolist()
                if capturers and not captured[m]:
                    captured_now[m] = True
                    capture_list.append(Capture(step=w._step, evader=m, capturers=tuple(capturers)))
    captures = tuple(capture_list)
    # rewards (eq. 14)
    safe_t = [t if t > 0 else 0 for t in tgt_list]
    # d_{t-1} to the same targets is the last step's d_t (the same positions): kept
    last_t, last_d = w._last_distances
    if fast is not None:
        same = last_t == safe_t
        d_prev = last_d if same else fast.target_distances(safe_t, before=True)
        d_now = fast.target_distances(safe_t)
    else:
        d_prev = last_d if last_t == safe_t else target_distances(p_prev, e_prev, safe_t)
        d_now = target_distances(p_now, e_now, safe_t)
    w._last_distances = (safe_t, d_now)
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
