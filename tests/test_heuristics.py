"""The greedy interceptor's queue-aware routing, on a real map's graph (no SUMO run)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

import maps
from pepcrl_tools.agents.heuristics import QUEUE_DELAY_S, GreedyInterceptor
from pepcrl_tools.sim import Scenario
from pepcrl_tools.sim.network import RoadNetwork


def _greedy() -> tuple[RoadNetwork, GreedyInterceptor]:
    path, _, _ = maps.resolve("grid4x5")
    net = RoadNetwork.from_file(path)
    return net, GreedyInterceptor(net, Scenario.parse("P6-E3"))


def _bv(net: RoadNetwork, per_edge: dict[int, int]) -> SimpleNamespace:
    bv = np.zeros(net.n_lanes, np.int16)
    for e, n in per_edge.items():
        bv[net.edges[e].lanes[0]] = n
    return SimpleNamespace(bv=bv)


def test_free_roads_give_shortest_distance_over_speed():
    net, g = _greedy()
    g.update_times(_bv(net, {}))
    for e in (0, 17, 50):
        dist = net.dist_from(e)
        t = np.array([g.time_to(x)[e] for x in range(net.n_edges)])
        assert np.array_equal(np.isinf(dist), np.isinf(t))
        ok = np.isfinite(dist)
        speed = net.edges[0].speed  # one limit on the grid
        assert np.allclose(t[ok], dist[ok] / speed)


def test_a_queue_on_the_shortest_route_sends_the_pursuer_round_it():
    net, g = _greedy()
    g.update_times(_bv(net, {}))
    # a pursuer edge and a goal with two turns that both lie on a shortest route
    found = None
    for e in range(net.n_edges):
        dist = net.dist_from(e)
        for goal in np.flatnonzero(np.isfinite(dist) & (dist > 0)):
            first = [
                int(x)
                for x in net.turn_edge[e]
                if x >= 0
                and x != goal
                and np.isclose(net.edges[x].length + net.dist_from(int(x))[goal], dist[goal])
            ]
            if len(set(first)) >= 2:
                found = (e, int(goal), first)
                break
        if found:
            break
    assert found is not None
    e, goal, first = found
    chosen = int(net.turn_edge[e, g.next_action(e, goal)])
    assert chosen in first
    # queue 20 background vehicles on the chosen first edge: the other way is quicker
    g.update_times(_bv(net, {chosen: 20}))
    assert g._time[chosen] > g._free_time[chosen] + 20 * QUEUE_DELAY_S - 1e-9
    rerouted = int(net.turn_edge[e, g.next_action(e, goal)])
    assert rerouted != chosen and rerouted in first
    # and once the queue is gone, it goes back to the first choice
    g.update_times(_bv(net, {}))
    assert int(net.turn_edge[e, g.next_action(e, goal)]) == chosen


def _frame(net: RoadNetwork, p_edges: list[int], e_edge: int) -> SimpleNamespace:
    lane = [net.edges[e].lanes[0] for e in p_edges]
    return SimpleNamespace(
        bv=np.zeros(net.n_lanes, np.int16),
        pursuer_lane=np.array(lane, np.int32),
        pursuer_pos=np.zeros(len(p_edges), np.float32),
        evader_lane=np.array([net.edges[e_edge].lanes[0]], np.int32),
        evader_pos=np.zeros(1, np.float32),
        evader_captured=np.zeros(1, bool),
    )


def test_pursuers_of_one_evader_spread_over_its_next_edges():
    net, g = _greedy()
    # an evader edge whose head junction has at least two exits with reverse edges
    ev = next(
        e for e in range(net.n_edges)
        if net.reverse_edge[e] >= 0
        and sum(net.reverse_edge[x] >= 0 for x in net.successors(e)) >= 2
    )  # fmt: skip
    g0 = g.meeting_edge(ev)
    cover = {g.meeting_edge(int(x)) for x in net.successors(ev)} - {g0}
    # five pursuers, all far from the evader, all on edges other than the targets
    far = [e for e in range(net.n_edges) if e not in cover | {g0, ev}][:5]
    frame = _frame(net, far, ev)
    g.update_times(frame)
    cost, goals = g.costs(frame)
    targets = g.assign(cost)
    assert (targets == 0).all() and goals[0] == g0
    dest = g.spread(frame, cost, goals, targets)
    ranked = sorted(range(5), key=lambda i: (cost[i, 0], i))
    assert dest[ranked[0]] == g0 and dest[ranked[1]] == g0  # two meet it head-on
    covered = {int(d) for d in dest} - {g0}
    assert covered and covered <= cover  # the others cover its exits, one each
    assert len(covered) == sum(int(d) != g0 for d in dest)
    # with only two pursuers, both go head-on
    two = _frame(net, far[:2], ev)
    cost2, goals2 = g.costs(two)
    assert (g.spread(two, cost2, goals2, g.assign(cost2)) == g0).all()
