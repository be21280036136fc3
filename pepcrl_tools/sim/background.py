"""Background traffic and lane counts: the part of a world step that is not the agents.

Background vehicles drive shortest routes to random destinations, are given a new one
near their route's end, are re-inserted when they leave, and are taken out of jams
(the rules are in :mod:`pepcrl_tools.sim.world`'s docstring). Lane counts (BV_t before
the agents are taken off) are read here once per step. Split out of
:mod:`pepcrl_tools.sim.world`; each function takes the world it serves.
"""

from __future__ import annotations

import bisect
from typing import TYPE_CHECKING

import libsumo
import libsumo._libsumo as _raw
import numpy as np

from pepcrl_tools.sim import fastpath

if TYPE_CHECKING:
    from pepcrl_tools.sim.world import PursuitWorld

_REROUTE_EVERY = 5
"""Steps between two polls of the background vehicles' route indices and waiting times."""

# The per-object getters of the hot path are called on libsumo's compiled module: the
# Python wrappers (``libsumo.lane.getLastStepVehicleNumber`` and so on) only forward
# their argument, and that frame cost 20-35 % of each call (benchmarks/libsumo_paths.py).
# Same functions, same values, same exceptions (libsumo.TraCIException).
_lane_vehicle_number = _raw.lane_getLastStepVehicleNumber
_route_index = _raw.vehicle_getRouteIndex
_waiting_time = _raw.vehicle_getWaitingTime


def prepare_lane_counts(w: PursuitWorld) -> None:
    """The SUMO lanes whose vehicles are counted and the normal lane each counts toward:
    every normal lane itself, every junction-internal lane the lane it leads into; and,
    where :mod:`~pepcrl_tools.sim.fastpath` is on, this episode's compiled reads (of the
    lanes and of the background vehicles; the agents' are set once they are added)."""
    present = set(libsumo.lane.getIDList())
    pairs = [(x, i) for x, i in w._lane_of.items() if x in present]
    w._count_ids = [x for x, _ in pairs]
    w._count_target = np.array([i for _, i in pairs], np.intp)
    lib = fastpath.library()
    w._fast = None
    if lib is not None:
        net = w.network
        w._fast = fastpath.Reads(
            lib, w._count_ids, w._count_target, net.n_lanes, w._lane_of, w._lane_edge
        )
        w._fast.set_background(w._bg_ids, w._bg_sorted, w._bg_route_len, w._bg_ask_from)


def count_lanes(w: PursuitWorld) -> None:
    """Vehicles of every kind per normal lane (``_bv_raw``), one getter call per lane
    (in one compiled loop where :mod:`~pepcrl_tools.sim.fastpath` is on)."""
    if w._fast is not None:
        bv = w._fast.lane_counts()
        if bv is not None:
            w._bv_raw = bv
            return
    ids = w._count_ids
    counts = np.fromiter(map(_lane_vehicle_number, ids), np.int64, len(ids))
    w._bv_raw = np.bincount(w._count_target, weights=counts, minlength=w.network.n_lanes).astype(
        np.int64
    )


def random_edge(w: PursuitWorld) -> int:
    """An edge of the main component, chosen with probability proportional to lane length."""
    i = bisect.bisect_right(w._edge_cdf, w._rng.random())
    return w._main_edge_list[min(i, len(w._main_edge_list) - 1)]


def attraction(w: PursuitWorld, load: list[float]) -> list[float]:
    """The probability with which each designated congested edge, at the load given for
    it (in order), attracts a re-routed vehicle: the ``p`` of the first bound of
    ``congestion_attraction`` that the load does not exceed, 0 above the last."""
    table = w.config.congestion_attraction
    probs = []
    for n in load:
        prob = 0.0
        for bound, p in table:  # (a loop, not next() over a generator: per call)
            if n <= bound:
                prob = p
                break
        probs.append(prob)
    return probs


def destination(w: PursuitWorld, probs: list[float] | None) -> int:
    """A background vehicle's next destination edge (congestion attraction first).

    ``probs`` holds, for each designated congested edge in order, the probability that
    it attracts the vehicle (:func:`attraction` of its current load; the same for every
    vehicle of one poll, so computed once a poll); one uniform draw per congested edge,
    all drawn at once, and the first edge whose draw falls below its probability wins."""
    if probs is not None and w._congested_list:
        draws = w._rng.random(len(w._congested_list)).tolist()
        for e, prob, u in zip(w._congested_list, probs, draws, strict=True):
            if u < prob:
                return e
    return w._random_edge()


def insert_background(w: PursuitWorld, vid: str, *, depart_pos: str) -> None:
    net = w.network
    for _ in range(20):
        start = w._random_edge()
        dest = w._random_edge()
        route = libsumo.simulation.findRoute(net.edges[start].id, net.edges[dest].id).edges
        if len(route) >= 1:
            break
    w._bg_serial += 1
    rid = f"rb{w._bg_serial}"
    libsumo.route.add(rid, list(route))
    libsumo.vehicle.add(
        vid, rid, depart="now", departPos=depart_pos, departSpeed="0", departLane="best"
    )
    w._bg_route_len[w._bg_index[vid]] = len(route)


def maintain_background(w: PursuitWorld) -> None:
    """Re-route background vehicles near their route's end; re-insert any that left;
    take background vehicles out of jams.

    Route indices are polled every ``_REROUTE_EVERY`` steps, and a vehicle is given a
    new destination once it is on its last two edges, so it rarely arrives between
    polls; one that does is re-inserted at once. At the same polls, a background
    vehicle that has stood still for ``SimConfig.background_jam_time`` seconds or more
    is removed and re-inserted at once at a random free place (counted in
    ``background_unjams``): the gridlock policy, which keeps a jam from deciding an
    episode without ever moving a pursuer or an evader."""
    w._bg_tick += 1
    arrived = libsumo.simulation.getArrivedIDList()
    pending = w._bg_pending
    if pending:
        gone = set(arrived)
        for vid in sorted(pending):
            if vid not in gone:
                w._insert_background(vid, depart_pos="random_free")
        pending.clear()
    if w._step % _REROUTE_EVERY == 0:
        # vehicles that arrived in this step are gone from SUMO until re-inserted below;
        # the polled vehicles' rows in the per-vehicle arrays are `rows`
        gone = set(arrived)
        if gone & w._bg_set:
            ids = [v for v in w._bg_ids if v not in gone]
            rows = np.array([w._bg_index[v] for v in ids], np.intp)
        else:
            ids, rows = w._bg_ids, w._bg_all
        fast = w._fast
        route_len = w._bg_route_len
        if fast is not None:
            due_at = fast.route_due(None if rows is w._bg_all else rows)
        else:
            try:
                indices = np.fromiter(map(_route_index, ids), np.int64, len(ids))
            except libsumo.TraCIException:
                indices = np.array([route_index(v) for v in ids], np.int64)
            # on its last two edges (a negative index: not yet departed)
            due_at = np.flatnonzero((indices >= 0) & (route_len[rows] - 2 <= indices)).tolist()
        due = [ids[j] for j in due_at]
        probs = attraction(w, edge_load(w)[w.congested_edges].tolist()) if due else None
        edges = w.network.edges
        for vid in due:
            target = edges[w._destination(probs)].id
            if fast is not None:
                fast.change_target(vid, target, w._bg_index[vid])
                continue
            try:
                libsumo.vehicle.changeTarget(vid, target)
                route_len[w._bg_index[vid]] = len(libsumo.vehicle.getRoute(vid))
            except libsumo.TraCIException:
                continue
        jam = w.config.background_jam_time
        if jam > 0:
            # A waiting time grows by at most one step length per step (it is the time
            # stood still since the vehicle last moved), so a vehicle whose last reading
            # plus the time since then is below the threshold cannot have reached it:
            # only the others are asked, from the tick its reading allows on (kept per
            # vehicle, a step early against rounding). Same unjams, in the same order,
            # as asking all.
            tick, ask_from, dt = w._bg_tick, w._bg_ask_from, w.config.step_length
            slack = jam - dt  # one step of slack against rounding
            if fast is not None:
                jammed = fast.jam_poll(None if rows is w._bg_all else rows, tick, slack, dt, jam)
            else:
                jammed = _jam_poll(w, ids, rows, tick, slack)
            for i in jammed:
                vid = w._bg_ids[i]
                try:
                    libsumo.vehicle.remove(vid)
                except libsumo.TraCIException:
                    continue
                w._bg_unjams += 1
                ask_from[i] = tick + slack / dt
                try:
                    w._insert_background(vid, depart_pos="random_free")
                except libsumo.TraCIException:
                    pending.add(vid)
    for vid in arrived:
        if vid in w._bg_set:
            w._insert_background(vid, depart_pos="random_free")
        elif vid in w._agent_index:
            w._reinsert_agent(vid)


def _jam_poll(
    w: PursuitWorld, ids: list[str], rows: np.ndarray, tick: int, slack: float
) -> list[int]:
    """The jam fuse's poll through libsumo's bindings (``fastpath.Reads.jam_poll`` has
    it compiled): each polled vehicle whose ``_bg_ask_from`` has come reads its waiting
    time and moves it on; the rows of those that waited the fuse or more, in order."""
    ask_from, dt, jam = w._bg_ask_from, w.config.step_length, w.config.background_jam_time
    asked = np.flatnonzero(ask_from[rows] <= tick).tolist()
    ask = [ids[j] for j in asked]
    try:
        waits = list(map(_waiting_time, ask))
    except libsumo.TraCIException:
        waits = [waiting_time(v) for v in ask]
    jammed = []
    for j, wait in zip(asked, waits, strict=True):
        i = int(rows[j])
        ask_from[i] = tick + (slack - wait) / dt
        if wait >= jam:
            jammed.append(i)
    return jammed


def waiting_time(vid: str) -> float:
    """Seconds the vehicle has stood still; 0 while it is not driving (or unknown)."""
    try:
        return libsumo.vehicle.getWaitingTime(vid)
    except libsumo.TraCIException:
        return 0.0


def route_index(vid: str) -> int:
    """The vehicle's index on its route; -1 while it is not driving (or unknown)."""
    try:
        return libsumo.vehicle.getRouteIndex(vid)
    except libsumo.TraCIException:
        return -1


def edge_load(w: PursuitWorld) -> np.ndarray:
    """Vehicles per edge now (all kinds; the attraction rule looks at lane fill)."""
    return np.bincount(w._lane_edge, weights=w._bv_raw, minlength=w.network.n_edges)
