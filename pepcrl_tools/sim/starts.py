"""Where pursuers and evaders start: slots on the edges leaving a start corner.

Each vehicle gets (edge, lane or None for SUMO's first, front position), 8 m apart;
a corner whose exits cannot hold them so spreads them over the lanes of the edges
around it (:func:`crowded_slots`). Split out of :mod:`pepcrl_tools.sim.world`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pepcrl_tools.sim.network import NetworkError

if TYPE_CHECKING:
    from pepcrl_tools.sim.world import PursuitWorld

_START_DEPTH = 3
"""Rings of junctions around a crowded start whose leaving edges take its vehicles."""


def start_slots(
    w: PursuitWorld, corner: str, count: int, role: str, taken: set[tuple[int, int | None]]
) -> list[tuple[int, int | None, float]]:
    """(edge, lane or None for SUMO's first, front position) for each vehicle starting
    at ``corner``: spread over the corner's outgoing edges, 8 m apart, the first one
    farthest ahead. Where those edges cannot hold them so (short edges at an imported
    network's border), see :func:`crowded_slots`."""
    outs = w.network.edges_leaving(corner)
    space = w.config.vehicle_length + w.config.min_gap + 0.5
    per_edge = [len(range(i, count, len(outs))) for i in range(len(outs))]
    result: list[tuple[int, int | None, float]] = []
    filled = [0] * len(outs)
    for k in range(count):
        i = k % len(outs)
        e = outs[i]
        j = filled[i]
        filled[i] += 1
        pos = w.config.vehicle_length + 1.0 + space * (per_edge[i] - 1 - j)
        if pos > w.network.edges[e].length - 1.0:
            return crowded_slots(w, corner, count, role, taken)
        result.append((e, None, pos))
    return result


def crowded_slots(
    w: PursuitWorld, corner: str, count: int, role: str, taken: set[tuple[int, int | None]]
) -> list[tuple[int, int | None, float]]:
    """Slots for a crowded start: every lane of the edges leaving the corner, then of
    the edges leaving the junctions those lead to, and so on (breadth first, up to
    ``_START_DEPTH`` junctions away), each lane filled from its front 8 m apart and
    the lanes of one ring taken in turn; lanes the other side starts on are skipped."""
    net, c = w.network, w.config
    space = c.vehicle_length + c.min_gap + 0.5
    ring, seen = [corner], {corner}
    slots: list[tuple[int, int | None, float]] = []
    for _ in range(_START_DEPTH):
        lanes: list[tuple[int, int, list[float]]] = []
        for j in ring:
            for e in net.edges_leaving(j):
                edge = net.edges[e]
                for li in edge.lanes:
                    sumo_lane = int(net.lanes[li].id.rsplit("_", 1)[1])
                    if (e, sumo_lane) in taken or (sumo_lane == 0 and (e, None) in taken):
                        continue
                    front = net.lanes[li].length - 1.0
                    n = int((front - c.vehicle_length - 0.5) // space) + 1
                    lanes.append((e, sumo_lane, [front - space * k for k in range(max(n, 0))]))
        for k in range(max((len(p) for _, _, p in lanes), default=0)):
            slots += [(e, ln, p[k]) for e, ln, p in lanes if k < len(p)]
        if len(slots) >= count:
            return slots[:count]
        ring = sorted({net.edges[e].to_node for j in ring for e in net.edges_leaving(j)} - seen)
        seen.update(ring)
        if not ring:
            break
    raise NetworkError(
        f"{net.path.name}: the {role} start {corner!r} cannot hold {count} vehicles, even "
        f"over the lanes of the edges leaving it and its neighbours "
        f"(--{role}-start picks another junction)"
    )
