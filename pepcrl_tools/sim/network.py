"""The road network as the pursuit world sees it, read from a SUMO ``.net.xml``.

Nothing here needs SUMO running: the lane graph, the L x L adjacency RT, the binary
lane codes C_l, the left/straight/right turn table and the shortest-path tables are
all derived from the file, so the recorder, the Rerun view and offline learners can
rebuild them from a log's attached network.

Conventions
-----------
* *Lanes* are the network's normal (non-internal) lanes, in file order; L of them.
* *Edges* are normal directed edges, in file order.
* Decisions are made on the *main component*: the largest strongly connected set of
  edges. Successors outside it are ignored, so a vehicle steered by the turn table
  never drives into a dead end it cannot leave.
* Turn table: ``turn_edge[e, a]`` is the edge reached from edge ``e`` by action
  ``a`` (0 left, 1 straight, 2 right). SUMO's connection ``dir`` attribute decides
  the class ('l'/'L' left, 's' straight, 'r'/'R' right, 't' turnaround). A missing
  turn falls back to the first available of left, straight, right, and only where
  none exists (a dead end) to the turnaround. Where two exits share a class (a right
  'r' and a sharp right 'R', as irregular and imported networks have), every exit is
  still reachable: of two, the sharper keeps the class and the other takes the
  straight slot; of three or more, left goes to the left-most, right to the
  right-most and straight to the 's' exit (else the middle one).
"""

from __future__ import annotations

import hashlib
import heapq
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

LEFT, STRAIGHT, RIGHT = 0, 1, 2
ACTIONS = ("left", "straight", "right")
_DIR_CLASS = {"l": LEFT, "L": LEFT, "s": STRAIGHT, "r": RIGHT, "R": RIGHT}
_DIR_RANK = {"l": 0, "s": 0, "r": 0, "L": 1, "R": 1}
_DIR_ORDER = {"L": 0, "l": 1, "s": 2, "r": 3, "R": 4}
"""Exits from left to right: sharp left, left, straight, right, sharp right."""


class NetworkError(ValueError):
    """The network file is missing, malformed, or unusable for pursuit."""


@dataclass(frozen=True)
class Lane:
    id: str
    edge: int
    """Index of the edge this lane belongs to."""
    length: float
    speed: float
    shape: np.ndarray
    """float64 (P, 2) polyline."""


@dataclass(frozen=True)
class Edge:
    id: str
    from_node: str
    to_node: str
    lanes: tuple[int, ...]
    length: float
    speed: float
    shape: np.ndarray
    """float64 (P, 2): the centre polyline of the edge (its first lane's shape)."""


@dataclass(frozen=True, kw_only=True)
class Starts:
    """Where pursuers and evaders start, and how far a default corner was moved."""

    pursuer: str
    """Junction the pursuers start at."""
    evader: str
    """Junction the evaders start at."""
    pursuer_corner: str
    """The pursuers' geometric corner (or the given junction)."""
    evader_corner: str
    """The evaders' geometric corner (or the given junction)."""
    pursuer_moved_m: float = 0.0
    """Metres from the geometric corner to the pursuers' junction (0 where not moved)."""
    evader_moved_m: float = 0.0
    """The same for the evaders."""
    given: tuple[bool, bool] = (False, False)
    """Whether each start was given by the user (--pursuer-start, --evader-start)."""

    def to_dict(self) -> dict[str, object]:
        return {
            "pursuer": self.pursuer,
            "evader": self.evader,
            "pursuer_corner": self.pursuer_corner,
            "evader_corner": self.evader_corner,
            "pursuer_moved_m": round(self.pursuer_moved_m, 1),
            "evader_moved_m": round(self.evader_moved_m, 1),
            "pursuer_given": self.given[0],
            "evader_given": self.given[1],
        }


@dataclass
class RoadNetwork:
    path: Path
    sha256: str
    junctions: list[str]
    junction_xy: np.ndarray
    junction_types: list[str]
    edges: list[Edge]
    lanes: list[Lane]
    rt: np.ndarray
    """bool (L, L): rt[i, j] iff a vehicle can drive directly from lane i to lane j."""
    edge_succ: list[dict[int, str]]
    """Per edge: successor edge -> SUMO dir letter (main component only)."""
    main_component: np.ndarray
    """bool (E,): edge lies on the largest strongly connected component."""
    internal_to_lane: dict[str, int]
    """Junction-internal lane id -> the normal lane it leads into."""
    lane_index: dict[str, int] = field(init=False)
    edge_index: dict[str, int] = field(init=False)
    turn_edge: np.ndarray = field(init=False)
    """int32 (E, 3): edge reached by left/straight/right after the fallback; -1 none."""
    reverse_edge: np.ndarray = field(init=False)
    """int32 (E,): the edge running the opposite way between the same junctions, or -1."""
    _dist_cache: dict[int, np.ndarray] = field(init=False, default_factory=dict, repr=False)
    _moves: list[list[int]] = field(init=False, default_factory=list, repr=False)

    def __post_init__(self) -> None:
        self.lane_index = {ln.id: i for i, ln in enumerate(self.lanes)}
        self.edge_index = {e.id: i for i, e in enumerate(self.edges)}
        self.turn_edge = self._build_turn_table()
        self._moves = [sorted({int(x) for x in row if x >= 0}) for row in self.turn_edge]
        pair = {(e.from_node, e.to_node): i for i, e in enumerate(self.edges)}
        self.reverse_edge = np.array(
            [pair.get((e.to_node, e.from_node), -1) for e in self.edges], dtype=np.int32
        )

    # ------------------------------------------------------------------ sizes
    @property
    def n_junctions(self) -> int:
        return len(self.junctions)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @property
    def n_lanes(self) -> int:
        return len(self.lanes)

    @property
    def code_bits(self) -> int:
        """Bits of the binary lane code C_l: enough to number every lane."""
        return max(1, math.ceil(math.log2(max(2, self.n_lanes))))

    def lane_codes(self) -> np.ndarray:
        """float32 (L, bits): row l is lane l's index in binary, most significant bit first."""
        bits = self.code_bits
        idx = np.arange(self.n_lanes, dtype=np.int64)[:, None]
        shifts = np.arange(bits - 1, -1, -1, dtype=np.int64)[None, :]
        return ((idx >> shifts) & 1).astype(np.float32)

    def neighbours(self) -> dict[str, set[str]]:
        """Junction -> the junctions joined to it by an edge in either direction."""
        out: dict[str, set[str]] = {j: set() for j in self.junctions}
        for e in self.edges:
            out.setdefault(e.from_node, set()).add(e.to_node)
            out.setdefault(e.to_node, set()).add(e.from_node)
        return out

    def dead_ends(self) -> list[str]:
        """Junctions joined to exactly one other junction (cul-de-sacs), in file order.

        SUMO types such a junction 'priority' where it has a turnaround and 'dead_end'
        where it has none; both count here."""
        nb = self.neighbours()
        return [j for j in self.junctions if len(nb.get(j, ())) == 1]

    def capacity(self, vehicle_space: float = 7.5) -> int:
        """Vehicles the main component's lanes can hold bumper to bumper."""
        total = sum(ln.length for ln in self.lanes if self.main_component[ln.edge])
        return int(total // vehicle_space)

    # ------------------------------------------------------------ turn table
    def _build_turn_table(self) -> np.ndarray:
        table = np.full((self.n_edges, 3), -1, dtype=np.int32)
        for e, succ in enumerate(self.edge_succ):
            exits = sorted(
                ((d, nxt) for nxt, d in succ.items() if d in _DIR_CLASS),
                key=lambda x: (_DIR_ORDER[x[0]], x[1]),
            )
            turnaround = min((n for n, d in succ.items() if d == "t"), default=-1)
            classes = {_DIR_CLASS[d] for d, _ in exits}
            slots: dict[int, int] = {}
            if len(classes) == len(exits):
                # one exit per class: each action takes its own class
                slots = {_DIR_CLASS[d]: nxt for d, nxt in exits}
            elif len(exits) == 2:
                # two exits of one class (say 'r' and 'R'): the sharper keeps the class,
                # the other takes the straight slot
                (_, a), (_, b) = exits
                cls = _DIR_CLASS[exits[0][0]]
                slots = {LEFT: a, STRAIGHT: b} if cls == LEFT else {STRAIGHT: a, RIGHT: b}
            else:
                # three or more exits with a shared class: left-most, straight (or the
                # middle one), right-most; a fourth exit and beyond are not reachable
                straight = [nxt for d, nxt in exits if d == "s"]
                slots = {
                    LEFT: exits[0][1],
                    STRAIGHT: straight[0] if straight else exits[len(exits) // 2][1],
                    RIGHT: exits[-1][1],
                }
            available = [slots[c] for c in (LEFT, STRAIGHT, RIGHT) if c in slots]
            fallback = available[0] if available else turnaround
            for a in (LEFT, STRAIGHT, RIGHT):
                table[e, a] = slots.get(a, fallback)
        return table

    def successors(self, edge: int, *, allow_turnaround: bool = False) -> list[int]:
        """Main-component successors of ``edge``, turnarounds only where nothing else exists."""
        succ = self.edge_succ[edge]
        out = [n for n, d in sorted(succ.items()) if d != "t"]
        if not out or allow_turnaround:
            out += [n for n, d in sorted(succ.items()) if d == "t" and n not in out]
        return out

    # --------------------------------------------------------- shortest paths
    def dist_from(self, edge: int) -> np.ndarray:
        """float64 (E,): metres driven from the end of ``edge`` to the start of each edge,
        by the moves a pursuer can make (the turn table's left, straight and right).

        The target edge's own length is not included; unreachable edges are inf.
        """
        cached = self._dist_cache.get(edge)
        if cached is not None:
            return cached
        moves = self._moves
        dist = np.full(self.n_edges, np.inf)
        heap: list[tuple[float, int]] = []
        for nxt in moves[edge]:
            if 0.0 < dist[nxt]:
                dist[nxt] = 0.0
                heap.append((0.0, nxt))
        heapq.heapify(heap)
        while heap:
            d, e = heapq.heappop(heap)
            if d > dist[e]:
                continue
            nd = d + self.edges[e].length
            for nxt in moves[e]:
                if nd < dist[nxt]:
                    dist[nxt] = nd
                    heapq.heappush(heap, (nd, nxt))
        dist.setflags(write=False)
        self._dist_cache[edge] = dist
        return dist

    def meeting_edges(self) -> np.ndarray:
        """int64 (E,): each edge's meeting edge, the main-component edge running the other
        way between the same junctions (the edge itself where there is none). A pursuer
        entering it drives head-on at a vehicle on the edge; the greedy interceptor and
        the DQNs' route features aim there."""
        rev = self.reverse_edge.astype(np.int64)
        ok = (rev >= 0) & self.main_component[np.maximum(rev, 0)]
        return np.where(ok, rev, np.arange(len(rev), dtype=np.int64))

    # ---------------------------------------------------------------- corners
    def start_corners(self) -> tuple[str, str]:
        """(pursuer corner, evader corner): the junctions nearest the bounding-box corners
        at minimal and maximal x + y, among junctions with an outgoing edge."""
        has_out = {e.from_node for e in self.edges}
        cand = [i for i, j in enumerate(self.junctions) if j in has_out]
        if not cand:
            raise NetworkError(f"{self.path.name}: no junction has an outgoing edge")
        s = self.junction_xy[cand].sum(axis=1)
        return self.junctions[cand[int(np.argmin(s))]], self.junctions[cand[int(np.argmax(s))]]

    def edges_leaving(self, junction: str, *, main_only: bool = True) -> list[int]:
        return [
            i
            for i, e in enumerate(self.edges)
            if e.from_node == junction and (self.main_component[i] or not main_only)
        ]

    def check_corners_connected(self) -> tuple[str, str]:
        """The junctions where pursuers and evaders start by default (see
        :meth:`start_junctions`)."""
        s = self.start_junctions()
        return s.pursuer, s.evader

    def start_junctions(self, pursuer: str | None = None, evader: str | None = None) -> Starts:
        """Where pursuers and evaders start: the given junction ids, or by default the
        geometric corners of :meth:`start_corners`.

        A default corner on the main component is used as it is. One on a dead-end spur
        or one-way stub that is still joined to the main component (as OSM imports often
        have) is moved to the main-component junction nearest to it, and the move is
        reported (:class:`Starts`). A corner cut off from the main component altogether
        means there is no route between the start corners: NetworkError. A given id that
        is not a junction, or has no edge on the main component leaving it, is a
        NetworkError naming valid junctions nearby."""
        on_main = {self.edges[i].from_node for i in np.flatnonzero(self.main_component)}
        joined = self._weakly_joined(on_main)
        main_j = [i for i, j in enumerate(self.junctions) if j in on_main]
        out: list[tuple[str, str, float]] = []
        for name, given, j in zip(
            ("pursuer", "evader"), (pursuer, evader), self.start_corners(), strict=True
        ):
            if given is not None:
                self._check_given_start(name, given, j, on_main, main_j)
                out.append((given, given, 0.0))
                continue
            if j in on_main:
                out.append((j, j, 0.0))
                continue
            if j not in joined or not main_j:
                raise NetworkError(
                    f"{self.path.name}: no route between the start corners ({name} corner "
                    f"{j!r} is cut off from the network's main connected component)"
                )
            xy = self.junction_xy[self.junctions.index(j)]
            d = np.linalg.norm(self.junction_xy[main_j] - xy, axis=1)
            k = int(np.argmin(d))
            out.append((self.junctions[main_j[k]], j, float(d[k])))
        (p, p_corner, p_moved), (e, e_corner, e_moved) = out
        if p == e:
            raise NetworkError(f"{self.path.name}: both start corners fall on junction {p!r}")
        return Starts(
            pursuer=p,
            evader=e,
            pursuer_corner=p_corner,
            evader_corner=e_corner,
            pursuer_moved_m=p_moved,
            evader_moved_m=e_moved,
            given=(pursuer is not None, evader is not None),
        )

    def _check_given_start(
        self, role: str, given: str, corner: str, on_main: set[str], main_j: list[int]
    ) -> None:
        if given in on_main:
            return
        known = given in self.junctions
        ref = given if known else corner
        xy = self.junction_xy[self.junctions.index(ref)]
        d = np.linalg.norm(self.junction_xy[main_j] - xy, axis=1)
        near = [self.junctions[main_j[int(k)]] for k in np.argsort(d, kind="stable")[:4]]
        why = (
            "has no edge leaving it on the network's main connected component"
            if known
            else "is not a junction of the network"
        )
        where = "it" if known else f"the default {role} corner {corner!r}"
        raise NetworkError(
            f"{self.path.name}: {role} start {given!r} {why}; valid junctions near {where}: "
            + ", ".join(repr(j) for j in near)
        )

    def _weakly_joined(self, seeds: set[str]) -> set[str]:
        """Junctions joined to ``seeds`` by edges taken in either direction."""
        nbrs: dict[str, set[str]] = {}
        for e in self.edges:
            nbrs.setdefault(e.from_node, set()).add(e.to_node)
            nbrs.setdefault(e.to_node, set()).add(e.from_node)
        seen = set(seeds)
        todo = list(seeds)
        while todo:
            for n in nbrs.get(todo.pop(), ()):
                if n not in seen:
                    seen.add(n)
                    todo.append(n)
        return seen

    # ------------------------------------------------------------- loading
    @classmethod
    def from_file(cls, path: str | Path) -> RoadNetwork:
        path = Path(path)
        if not path.is_file():
            raise NetworkError(f"{path}: network file not found")
        return cls.from_bytes(path.read_bytes(), name=path)

    @classmethod
    def from_bytes(cls, data: bytes, *, name: str | Path = "<net.xml>") -> RoadNetwork:
        """Parse a network held in memory, e.g. the net.xml attached to a log."""
        path = Path(name)
        try:
            root = ET.fromstring(data)
        except ET.ParseError as exc:
            raise NetworkError(f"{path.name}: malformed network XML ({exc})") from None
        if root.tag != "net":
            raise NetworkError(f"{path.name}: not a SUMO network (root element <{root.tag}>)")
        try:
            from pepcrl_tools.sim.netxml import parse

            return parse(path, hashlib.sha256(data).hexdigest(), root)
        except (KeyError, ValueError) as exc:
            if isinstance(exc, NetworkError):
                raise
            raise NetworkError(f"{path.name}: malformed network ({exc!r})") from None
