"""Non-learning pursuers: ``random`` and ``greedy`` (interception). No torch.

``greedy`` is the reference a user tries first, so it must be strong. Chasing an
evader's current position along the shortest path ends behind it, where a car
of the same speed never closes in. Instead every pursuer drives to *meet* its
evader head-on:

* The meeting edge of evader m is the reverse of the edge it drives on (the edge
  leaving the junction it heads for, back towards it); where a one-way street has
  no reverse, it is the evader's own edge.
* Cost c[n, m] is the expected travel time of pursuer n to the start of that
  meeting edge, 0 if n is already on it in front of the evader. An edge's travel
  time is its free-flow time (length / speed limit) plus ``QUEUE_DELAY_S`` seconds
  for each background vehicle per lane on it (BV_t, in the frame). On a congested
  map (grid4x5: 500 background vehicles and traffic lights) pure road distance
  sends every pursuer through the same jammed centre queues while the evader runs
  free on the rim; pricing queues lets them go round.
* Assignment: while some evader has no pursuer, the cheapest (pursuer, evader)
  pair among unassigned pursuers and uncovered evaders is fixed; the remaining
  pursuers take their cheapest evader. So every evader gets at least one pursuer
  while N >= M.
* Spread: an evader's two cheapest pursuers drive to its meeting edge; from a
  third on, its pursuers cover the edges the evader may turn into next (see
  ``spread``), so that they do not all queue on one route behind each other.
* Each pursuer takes the turn whose edge lies on a quickest path (same travel
  times) to its destination edge. Targets and routes are recomputed every step, so
  when an evader turns, the meeting edge moves to the next junction ahead of it.
"""

from __future__ import annotations

import heapq

import numpy as np

from pepcrl_tools.policy import Decision
from pepcrl_tools.sim.config import Scenario
from pepcrl_tools.sim.network import STRAIGHT, RoadNetwork
from pepcrl_tools.sim.targets import cover_targets, nearest_targets
from pepcrl_tools.sim.types import StepFrame

__all__ = ["HEURISTICS", "GreedyInterceptor", "RandomPolicy", "make_heuristic", "nearest_targets"]

HEURISTICS = ("random", "greedy")

QUEUE_DELAY_S = 2.0
"""Seconds of expected delay per background vehicle per lane on an edge (about one
queue discharge headway at a junction)."""


class RandomPolicy:
    """Uniformly random turns every step; targets are the nearest evader (for eq. 14)."""

    name = "random"

    def __init__(self, network: RoadNetwork, scenario: Scenario, seed: int = 0) -> None:
        self.scenario = scenario
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int) -> None:
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xA11]))

    def act(self, frame: StepFrame) -> Decision:
        n = self.scenario.n_pursuers
        return Decision(actions=self._rng.integers(0, 3, n), targets=nearest_targets(frame))


class GreedyInterceptor:
    """Interception heuristic: assign by road-network meeting cost, drive to meet head-on."""

    name = "greedy"

    def __init__(self, network: RoadNetwork, scenario: Scenario, seed: int = 0) -> None:
        self.network = network
        self.scenario = scenario
        self._lane_edge = np.array([ln.edge for ln in network.lanes], dtype=np.int64)
        self._edge_len = np.array([e.length for e in network.edges], dtype=np.float64)
        self._free_time = np.array(
            [e.length / max(e.speed, 0.1) for e in network.edges], dtype=np.float64
        )
        self._lane_count = np.array([len(e.lanes) for e in network.edges], dtype=np.float64)
        self._pred: list[list[int]] = [[] for _ in network.edges]
        for e, row in enumerate(network.turn_edge):
            for x in sorted({int(x) for x in row if x >= 0}):
                self._pred[x].append(e)
        self._time = self._free_time.copy()
        self._time_cache: dict[int, np.ndarray] = {}
        self._meet = network.meeting_edges()

    def reset(self, seed: int) -> None:  # deterministic: nothing to seed
        del seed

    def meeting_edge(self, evader_edge: int) -> int:
        return int(self._meet[evader_edge])

    def update_times(self, frame: StepFrame) -> None:
        """Edge travel times for this frame: free-flow time plus the queue of BV_t."""
        per_edge = np.bincount(
            self._lane_edge, weights=np.asarray(frame.bv, np.float64), minlength=len(self._edge_len)
        )
        self._time = self._free_time + QUEUE_DELAY_S * per_edge / self._lane_count
        self._time_cache = {}

    def time_to(self, goal: int) -> np.ndarray:
        """(E,) seconds from the end of each edge to the start of ``goal`` (inf: unreachable;
        0 for the edges that lead straight into it). One backward Dijkstra per goal."""
        cached = self._time_cache.get(goal)
        if cached is not None:
            return cached
        pred, w = self._pred, self._time
        dist = np.full(len(w), np.inf)
        heap: list[tuple[float, int]] = []
        for e in pred[goal]:
            dist[e] = 0.0
            heap.append((0.0, e))
        heapq.heapify(heap)
        while heap:
            d, x = heapq.heappop(heap)
            if d > dist[x]:
                continue
            nd = d + float(w[x])
            for e in pred[x]:
                if nd < dist[e]:
                    dist[e] = nd
                    heapq.heappush(heap, (nd, e))
        self._time_cache[goal] = dist
        return dist

    def costs(self, frame: StepFrame) -> tuple[np.ndarray, np.ndarray]:
        """(N, M) meeting costs in seconds (inf for captured evaders) and the (M,) meeting
        edges. Uses the edge times of the last ``update_times``."""
        p_edge = self._lane_edge[frame.pursuer_lane]
        e_edge = self._lane_edge[frame.evader_lane]
        goals = np.array([self.meeting_edge(int(e)) for e in e_edge], dtype=np.int64)
        n, m = len(p_edge), len(e_edge)
        cost = np.full((n, m), np.inf)
        for i in range(n):
            pe, pos = int(p_edge[i]), float(frame.pursuer_pos[i])
            rest = max(0.0, self._edge_len[pe] - pos) / self._edge_len[pe] * self._time[pe]
            for j in range(m):
                if frame.evader_captured[j]:
                    continue
                g = int(goals[j])
                ahead = self._edge_len[g] - float(frame.evader_pos[j]) if g != e_edge[j] else 0.0
                if pe == g and (g == e_edge[j] or pos <= ahead):
                    cost[i, j] = 0.0
                else:
                    cost[i, j] = rest + self.time_to(g)[pe]
        return cost, goals

    def assign(self, cost: np.ndarray) -> np.ndarray:
        """Every evader first, cheapest pair first (sim.targets.cover_targets)."""
        return cover_targets(cost)

    def next_action(self, edge: int, goal: int) -> int:
        net = self.network
        if edge == goal:
            return STRAIGHT
        best, best_cost = STRAIGHT, np.inf
        for a in range(3):
            x = int(net.turn_edge[edge, a])
            if x < 0:
                continue
            c = 0.0 if x == goal else self._time[x] + self.time_to(goal)[x]
            if c < best_cost - 1e-9:
                best, best_cost = a, c
        return best

    def act(self, frame: StepFrame) -> Decision:
        self.update_times(frame)
        cost, goals = self.costs(frame)
        targets = self.assign(cost)
        p_edge = self._lane_edge[frame.pursuer_lane]
        dest = self.spread(frame, cost, goals, targets)
        actions = np.full(len(targets), STRAIGHT, np.int64)
        for i, t in enumerate(targets):
            if t >= 0:
                actions[i] = self.next_action(int(p_edge[i]), int(dest[i]))
        return Decision(actions=actions, targets=targets)

    def spread(
        self, frame: StepFrame, cost: np.ndarray, goals: np.ndarray, targets: np.ndarray
    ) -> np.ndarray:
        """(N,) edge each pursuer drives to. An evader's two cheapest pursuers take its
        meeting edge; any further ones cover the evader's possible next edges: for each
        exit x of the junction it heads for, the meeting edge reverse(x), where a pursuer
        meets it head-on if it turns into x. One pursuer per exit, cheapest pair first;
        the rest take the meeting edge. A pursuer that reached its exit's reverse edge
        heads for the meeting edge (one turn on from there). Without this, the last
        evaders draw every pursuer onto one route, where they queue behind each other."""
        net = self.network
        p_edge = self._lane_edge[frame.pursuer_lane]
        e_edge = self._lane_edge[frame.evader_lane]
        dest = np.array([goals[t] if t >= 0 else -1 for t in targets], np.int64)
        for j in np.unique(targets[targets >= 0]):
            mine = [int(i) for i in np.flatnonzero(targets == j)]
            g0, ev = int(goals[j]), int(e_edge[j])
            if len(mine) < 3 or g0 == ev:
                continue
            others = sorted(mine, key=lambda i: (cost[i, j], i))[2:]
            cover = []
            for x in net.successors(ev):
                c = self.meeting_edge(int(x))
                if c != x and c != g0 and c not in cover:
                    cover.append(c)
            pairs = []
            for i in others:
                pe = int(p_edge[i])
                rest = max(0.0, self._edge_len[pe] - float(frame.pursuer_pos[i]))
                rest = rest / self._edge_len[pe] * self._time[pe]
                for c in cover:
                    t = 0.0 if pe == c else rest + float(self.time_to(c)[pe])
                    if np.isfinite(t):
                        pairs.append((t, i, c))
            pairs.sort()
            used_p: set[int] = set()
            used_c: set[int] = set()
            for _, i, c in pairs:
                if i in used_p or c in used_c:
                    continue
                used_p.add(i)
                used_c.add(c)
                dest[i] = g0 if int(p_edge[i]) == c else c
        return dest


def make_heuristic(
    name: str, network: RoadNetwork, scenario: Scenario, seed: int = 0
) -> RandomPolicy | GreedyInterceptor:
    if name == "random":
        return RandomPolicy(network, scenario, seed)
    if name == "greedy":
        return GreedyInterceptor(network, scenario, seed)
    raise ValueError(f"unknown heuristic {name!r}; known: {', '.join(HEURISTICS)}")
