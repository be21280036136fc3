"""Non-learning pursuers: ``random`` and ``greedy`` (interception). No torch.

``greedy`` is the reference a user tries first, so it must be strong. Chasing an
evader's current position along the shortest path ends behind it, where a car
of the same speed never closes in. Instead every pursuer drives to *meet* its
evader head-on:

* The meeting edge of evader m is the reverse of the edge it drives on (the edge
  leaving the junction it heads for, back towards it); where a one-way street has
  no reverse, it is the evader's own edge.
* Cost c[n, m] is the road distance from pursuer n to the start of that meeting
  edge, 0 if n is already on it in front of the evader.
* Assignment: while some evader has no pursuer, the cheapest (pursuer, evader)
  pair among unassigned pursuers and uncovered evaders is fixed; the remaining
  pursuers take their cheapest evader. So every evader gets at least one pursuer
  while N >= M.
* Each pursuer takes the turn whose edge lies on a shortest path to its meeting
  edge. Targets and routes are recomputed every step, so when an evader turns, the
  meeting edge moves to the next junction ahead of it.
"""

from __future__ import annotations

import numpy as np

from pepcrl_tools.policy import Decision
from pepcrl_tools.sim.config import Scenario
from pepcrl_tools.sim.network import STRAIGHT, RoadNetwork
from pepcrl_tools.sim.targets import nearest_targets
from pepcrl_tools.sim.types import NO_TARGET, StepFrame

__all__ = ["HEURISTICS", "GreedyInterceptor", "RandomPolicy", "make_heuristic", "nearest_targets"]

HEURISTICS = ("random", "greedy")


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

    def reset(self, seed: int) -> None:  # deterministic: nothing to seed
        del seed

    def meeting_edge(self, evader_edge: int) -> int:
        rev = int(self.network.reverse_edge[evader_edge])
        return rev if rev >= 0 and self.network.main_component[rev] else evader_edge

    def costs(self, frame: StepFrame) -> tuple[np.ndarray, np.ndarray]:
        """(N, M) meeting costs (inf for captured evaders) and the (M,) meeting edges."""
        net = self.network
        p_edge = self._lane_edge[frame.pursuer_lane]
        e_edge = self._lane_edge[frame.evader_lane]
        goals = np.array([self.meeting_edge(int(e)) for e in e_edge], dtype=np.int64)
        n, m = len(p_edge), len(e_edge)
        cost = np.full((n, m), np.inf)
        for i in range(n):
            pe, pos = int(p_edge[i]), float(frame.pursuer_pos[i])
            rest = max(0.0, self._edge_len[pe] - pos)
            dist = net.dist_from(pe)
            for j in range(m):
                if frame.evader_captured[j]:
                    continue
                g = int(goals[j])
                ahead = self._edge_len[g] - float(frame.evader_pos[j]) if g != e_edge[j] else 0.0
                if pe == g and (g == e_edge[j] or pos <= ahead):
                    cost[i, j] = 0.0
                else:
                    cost[i, j] = rest + dist[g]
        return cost, goals

    def assign(self, cost: np.ndarray) -> np.ndarray:
        n, m = cost.shape
        targets = np.full(n, NO_TARGET, np.int64)
        alive = np.isfinite(cost).any(axis=0)
        if not alive.any():
            return targets
        work = cost.copy()
        work[:, ~alive] = np.inf
        uncovered = set(np.flatnonzero(alive).tolist())
        while uncovered and (targets < 0).any():
            sub = work.copy()
            sub[targets >= 0, :] = np.inf
            sub[:, [j for j in range(m) if j not in uncovered]] = np.inf
            if not np.isfinite(sub).any():
                break
            i, j = np.unravel_index(int(np.argmin(sub)), sub.shape)
            targets[i] = j
            uncovered.discard(int(j))
        free = targets < 0
        if free.any():
            fallback = np.where(np.isfinite(work), work, 1e18)
            targets[free] = fallback[free].argmin(axis=1)
        return targets

    def next_action(self, edge: int, goal: int) -> int:
        net = self.network
        if edge == goal:
            return STRAIGHT
        best, best_cost = STRAIGHT, np.inf
        for a in range(3):
            x = int(net.turn_edge[edge, a])
            if x < 0:
                continue
            c = 0.0 if x == goal else self._edge_len[x] + net.dist_from(x)[goal]
            if c < best_cost - 1e-9:
                best, best_cost = a, c
        return best

    def act(self, frame: StepFrame) -> Decision:
        cost, goals = self.costs(frame)
        targets = self.assign(cost)
        p_edge = self._lane_edge[frame.pursuer_lane]
        actions = np.full(len(targets), STRAIGHT, np.int64)
        for i, t in enumerate(targets):
            if t >= 0:
                actions[i] = self.next_action(int(p_edge[i]), int(goals[t]))
        return Decision(actions=actions, targets=targets)


def make_heuristic(
    name: str, network: RoadNetwork, scenario: Scenario, seed: int = 0
) -> RandomPolicy | GreedyInterceptor:
    if name == "random":
        return RandomPolicy(network, scenario, seed)
    if name == "greedy":
        return GreedyInterceptor(network, scenario, seed)
    raise ValueError(f"unknown heuristic {name!r}; known: {', '.join(HEURISTICS)}")
