"""The agents' routes: pursuers' turn routes with look-ahead, evaders' random walks, and
re-inserting an agent that a teleport took off the network.

Split out of :mod:`pepcrl_tools.sim.world`; each function takes the world it serves.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import libsumo

from pepcrl_tools.sim.network import STRAIGHT
from pepcrl_tools.sim.sumo_setup import AGENT_TYPE

if TYPE_CHECKING:
    from pepcrl_tools.sim.world import PursuitWorld

log = logging.getLogger("pepcrl_tools.sim.world")

_LOOKAHEAD = 2
"""Straight edges planned beyond a pursuer's chosen next edge."""


def reinsert_agent(w: PursuitWorld, vid: str) -> None:
    """An agent that left the network (a teleport past its route's end) comes back at
    the start of the last edge SUMO had planned for it; counted as an agent teleport."""
    i = w._agent_index[vid]
    if i >= w.scenario.n_pursuers and w._captured[i - w.scenario.n_pursuers]:
        return
    plan = w._planned[i] or [int(w._cur_edge[i])]
    e = plan[-1]
    w._cur_edge[i] = e
    w._prev_edge[i] = -1
    w._on_internal[i] = False
    if i >= w.scenario.n_pursuers:
        w._planned[i] = w._random_walk(e)
    else:
        w._planned[i] = w._lookahead(e, int(w.network.turn_edge[e, STRAIGHT]))
    w._bg_serial += 1
    rid = f"ra{w._bg_serial}"
    libsumo.route.add(rid, [w.network.edges[x].id for x in w._planned[i]])
    libsumo.vehicle.add(
        vid,
        rid,
        typeID=AGENT_TYPE,
        depart="now",
        departPos="base",
        departSpeed="0",
        departLane="best",
    )
    w._agent_reinserted += 1
    log.info(
        "agent %s left the network after a teleport; re-inserted on %s",
        vid,
        w.network.edges[e].id,
    )


def lookahead(w: PursuitWorld, cur: int, nxt: int) -> list[int]:
    path = [cur, nxt]
    for _ in range(_LOOKAHEAD):
        path.append(int(w.network.turn_edge[path[-1], STRAIGHT]))
    return path


def random_walk(w: PursuitWorld, cur: int, length: int = 4) -> list[int]:
    path = [cur]
    for _ in range(length):
        succ = w.network.successors(path[-1])
        path.append(int(succ[int(w._rng.integers(len(succ)))]))
    return path


def set_route(w: PursuitWorld, idx: int, vid: str, path: list[int]) -> None:
    net = w.network
    edges = [net.edges[x].id for x in path]
    if w._on_internal[idx] and w._prev_edge[idx] >= 0:
        edges = [net.edges[w._prev_edge[idx]].id, *edges]
    try:
        libsumo.vehicle.setRoute(vid, edges)
        w._planned[idx] = path
    except libsumo.TraCIException as exc:
        log.debug("route %s for %s refused: %s", edges, vid, exc)
