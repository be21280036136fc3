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
