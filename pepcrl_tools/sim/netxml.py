"""Reading a SUMO ``.net.xml`` into a :class:`~pepcrl_tools.sim.network.RoadNetwork`.

:func:`parse` takes the parsed XML root: the normal edges and their drivable lanes (for
passenger cars), junction positions and types, the connections between normal lanes
(and which internal lanes lead where), the lane adjacency RT, the edge successors with
SUMO's direction classes, and the main component (the largest strongly connected set of
edges, :func:`_largest_scc`). :meth:`RoadNetwork.from_file` and ``from_bytes`` call it
and turn a malformed file into a one-line :class:`NetworkError`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from pepcrl_tools.sim.network import _DIR_RANK, Edge, Lane, NetworkError, RoadNetwork


def parse(path: Path, sha: str, root: ET.Element) -> RoadNetwork:
    """The network of ``root`` (read from ``path``, whose bytes hash to ``sha``)."""
    edges: list[Edge] = []
    lanes: list[Lane] = []
    for el in root.iter("edge"):
        if el.get("function") in ("internal", "walkingarea", "crossing"):
            continue
        e_idx = len(edges)
        lane_ids: list[int] = []
        lane_els = [ln for ln in el.iter("lane") if _drivable(ln)]
        if not lane_els:
            continue
        for ln in lane_els:
            lane_ids.append(len(lanes))
            lanes.append(
                Lane(
                    id=ln.attrib["id"],
                    edge=e_idx,
                    length=float(ln.attrib["length"]),
                    speed=float(ln.attrib["speed"]),
                    shape=_shape(ln.get("shape", "")),
                )
            )
        first = lanes[lane_ids[0]]
        edges.append(
            Edge(
                id=el.attrib["id"],
                from_node=el.attrib["from"],
                to_node=el.attrib["to"],
                lanes=tuple(lane_ids),
                length=first.length,
                speed=max(lanes[i].speed for i in lane_ids),
                shape=_shape(el.get("shape", "")) if el.get("shape") else first.shape,
            )
        )
    if not edges:
        raise NetworkError(f"{path.name}: the network has no drivable edges")
    lane_index = {ln.id: i for i, ln in enumerate(lanes)}
    edge_index = {e.id: i for i, e in enumerate(edges)}

    junctions: list[str] = []
    jxy: list[tuple[float, float]] = []
    jtypes: list[str] = []
    for el in root.iter("junction"):
        if el.get("type") == "internal":
            continue
        junctions.append(el.attrib["id"])
        jxy.append((float(el.attrib["x"]), float(el.attrib["y"])))
        jtypes.append(el.get("type", ""))

    n_l = len(lanes)
    rt = np.zeros((n_l, n_l), dtype=bool)
    succ_all: list[dict[int, str]] = [{} for _ in edges]
    internal_to_lane: dict[str, int] = {}
    internal_links: list[tuple[str, str]] = []
    for c in root.iter("connection"):
        frm, to = c.attrib["from"], c.attrib["to"]
        from_lane_id = f"{frm}_{c.attrib['fromLane']}"
        to_lane_id = f"{to}_{c.attrib['toLane']}"
        via = c.get("via")
        if to in edge_index and to_lane_id in lane_index:
            target = lane_index[to_lane_id]
            if via:
                internal_to_lane[via] = target
            if frm.startswith(":"):
                internal_to_lane[from_lane_id] = target
        elif frm.startswith(":") and via:
            internal_links.append((via, from_lane_id))
        if frm in edge_index and to in edge_index:
            fl, tl = lane_index.get(from_lane_id), lane_index.get(to_lane_id)
            if fl is None or tl is None:
                continue
            rt[fl, tl] = True
            fe, te = edge_index[frm], edge_index[to]
            d = c.get("dir", "s")
            prev = succ_all[fe].get(te)
            if prev is None or _DIR_RANK.get(d, 2) < _DIR_RANK.get(prev, 2):
                succ_all[fe][te] = d
    # internal chains: a via lane of an internal connection leads where its source leads
    for _ in range(4):
        for via, src in internal_links:
            if via not in internal_to_lane and src in internal_to_lane:
                internal_to_lane[via] = internal_to_lane[src]

    main = _largest_scc(succ_all)
    edge_succ = [
        {n: d for n, d in s.items() if main[n]} if main[i] else {}
        for i, s in enumerate(succ_all)
    ]
    return RoadNetwork(
        path=path,
        sha256=sha,
        junctions=junctions,
        junction_xy=np.asarray(jxy, dtype=np.float64).reshape(-1, 2),
        junction_types=jtypes,
        edges=edges,
        lanes=lanes,
        rt=rt,
        edge_succ=edge_succ,
        main_component=main,
        internal_to_lane=internal_to_lane,
    )


def _drivable(lane: ET.Element) -> bool:
    allow = lane.get("allow")
    disallow = lane.get("disallow", "")
    if allow is not None:
        return "passenger" in allow.split() or "all" in allow.split()
    return "passenger" not in disallow.split() and "all" not in disallow.split()


def _shape(text: str) -> np.ndarray:
    pts = [tuple(float(v) for v in p.split(",")[:2]) for p in text.split()]
    return np.asarray(pts, dtype=np.float64).reshape(-1, 2)


def _largest_scc(succ: list[dict[int, str]]) -> np.ndarray:
    """Mask of the largest strongly connected component of the edge graph (iterative Tarjan)."""
    n = len(succ)
    index = [-1] * n
    low = [0] * n
    on_stack = [False] * n
    stack: list[int] = []
    best: list[int] = []
    counter = 0
    adj = [sorted(s) for s in succ]
    for root in range(n):
        if index[root] >= 0:
            continue
        work = [(root, 0)]
        while work:
            v, pi = work[-1]
            if pi == 0:
                index[v] = low[v] = counter
                counter += 1
                stack.append(v)
                on_stack[v] = True
            if pi < len(adj[v]):
                work[-1] = (v, pi + 1)
                w = adj[v][pi]
                if index[w] < 0:
                    work.append((w, 0))
                elif on_stack[w]:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                u = work[-1][0]
                low[u] = min(low[u], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack[w] = False
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > len(best):
                    best = comp
    mask = np.zeros(n, dtype=bool)
    mask[best] = True
    return mask
