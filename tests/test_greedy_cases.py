"""The greedy interceptor case by case: edge times, the backward Dijkstra, meeting costs,
the turn it takes and how the pursuers of one evader spread, each against a value worked
out here (by the formula of the module docstring, or by a brute-force search written
independently of the interceptor's). The outcome-level checks (SR on the standard maps)
are in ``benchmarks/greedy_table.py``; the queue-routing check is in test_heuristics.py.
No SUMO run."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from netxml import star_net, write

import maps
from pepcrl_tools.agents.heuristics import (
    QUEUE_DELAY_S,
    GreedyInterceptor,
    RandomPolicy,
    make_heuristic,
)
from pepcrl_tools.sim import Scenario
from pepcrl_tools.sim.network import STRAIGHT, RoadNetwork


@pytest.fixture(scope="module")
def grid() -> RoadNetwork:
    path, _, _ = maps.resolve("grid4x5")
    return RoadNetwork.from_file(path)


def _greedy(net: RoadNetwork) -> GreedyInterceptor:
    return GreedyInterceptor(net, Scenario.parse("P6-E3"))


def _queues(net: RoadNetwork, seed: int) -> np.ndarray:
    """A BV_t with 0-6 vehicles on every lane: edge times far from uniform."""
    return np.random.default_rng(seed).integers(0, 7, net.n_lanes).astype(np.int16)


def _brute_time_to(net: RoadNetwork, w: np.ndarray, goal: int) -> np.ndarray:
    """Seconds from the end of each edge to the start of ``goal`` over the turn table,
    by Bellman-Ford relaxation (no heap, no early exit)."""
    succ = [sorted({int(x) for x in row if x >= 0}) for row in net.turn_edge]
    dist = np.full(net.n_edges, np.inf)
    for e in range(net.n_edges):
        if goal in succ[e]:
            dist[e] = 0.0
    for _ in range(net.n_edges):
        new = dist.copy()
        for e in range(net.n_edges):
            for x in succ[e]:
                if x != goal:
                    new[e] = min(new[e], w[x] + dist[x])
        if np.array_equal(new, dist):
            break
        dist = new
    return dist


def _frame(net, p_edges, p_pos, e_edges, e_pos, captured=None, bv=None):
    return SimpleNamespace(
        bv=np.zeros(net.n_lanes, np.int16) if bv is None else bv,
        pursuer_lane=np.array([net.edges[e].lanes[0] for e in p_edges], np.int32),
        pursuer_pos=np.array(p_pos, np.float32),
        evader_lane=np.array([net.edges[e].lanes[0] for e in e_edges], np.int32),
        evader_pos=np.array(e_pos, np.float32),
        evader_captured=np.zeros(len(e_edges), bool) if captured is None else np.array(captured),
    )


def test_edge_times_are_free_flow_plus_the_queue_per_lane(tmp_path):
    """t_e = length / speed + QUEUE_DELAY_S x (vehicles on e's lanes) / (e's lanes), on a
    net whose edge AB has two lanes (the standard maps have one lane everywhere)."""
    text = star_net([("AB", "BC", "s"), ("CB", "BA", "s")])
    two = text.replace(
        '<lane id="AB_0" index="0" speed="20.00" length="100.00" shape="0,0 100,0"/>',
        '<lane id="AB_0" index="0" speed="20.00" length="100.00" shape="0,0 100,0"/>\n'
        '    <lane id="AB_1" index="1" speed="20.00" length="100.00" shape="0,3 100,3"/>',
    )
    assert two != text
    net = RoadNetwork.from_file(write(tmp_path, "two.net.xml", two))
    g = _greedy(net)
    ab = net.edge_index["AB"]
    assert len(net.edges[ab].lanes) == 2
    bv = np.zeros(net.n_lanes, np.int16)
    bv[net.edges[ab].lanes[0]], bv[net.edges[ab].lanes[1]] = 3, 1
    bc = net.edge_index["BC"]
    bv[net.edges[bc].lanes[0]] = 2
    g.update_times(SimpleNamespace(bv=bv))
    assert g._time[ab] == pytest.approx(100.0 / 20.0 + QUEUE_DELAY_S * 4 / 2)
    assert g._time[bc] == pytest.approx(100.0 / 20.0 + QUEUE_DELAY_S * 2)
    free = [e for e in range(net.n_edges) if e not in (ab, bc)]
    np.testing.assert_allclose(g._time[free], [net.edges[e].length / 20.0 for e in free])


def test_time_to_is_the_quickest_path_under_uneven_queues(grid):
    g = _greedy(grid)
    for seed in (0, 1):
        g.update_times(SimpleNamespace(bv=_queues(grid, seed)))
        for goal in (0, 31, 77):
            got = g.time_to(goal)
            want = _brute_time_to(grid, g._time, goal)
            np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
            ok = np.isfinite(want)
            np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12)
            assert got is g.time_to(goal)  # cached until the next update_times


def _head_on(net):
    """An evader edge ev with a reverse edge g (its meeting edge), and a third edge."""
    ev = next(e for e in range(net.n_edges) if net.reverse_edge[e] >= 0)
    return ev, int(net.reverse_edge[ev])


def test_meeting_costs_by_hand(grid):
    """c[n, m] = (L - pos) / L x t_pe + time_to(meeting edge)[pe]; 0 on the meeting edge
    in front of the evader (pos <= L - evader pos, the edge shared head-on), the full
    formula once it is past; inf for a captured evader, whatever its column."""
    g = _greedy(grid)
    bv = _queues(grid, 3)
    ev, meet = _head_on(grid)
    length = grid.edges[meet].length
    other = next(e for e in range(grid.n_edges) if e not in (ev, meet))
    ev2 = next(e for e in range(grid.n_edges) if e not in (ev, meet, other)
               and grid.reverse_edge[e] >= 0)  # fmt: skip
    e_pos = 30.0
    ahead = length - e_pos
    # pursuers: far away mid-edge, far away at the very end of its edge, on the meeting
    # edge well before, just before and past the evader (exactly at it is not tested:
    # float32 positions rarely sum to the float64 length)
    p_edges = [other, other, meet, meet, meet]
    p_pos = [25.0, grid.edges[other].length, ahead - 10.0, ahead - 0.01, ahead + 10.0]
    frame = _frame(grid, p_edges, p_pos, [ev2, ev], [10.0, e_pos], captured=[True, False],
                   bv=bv)  # fmt: skip
    g.update_times(frame)
    cost, goals = g.costs(frame)
    assert goals.tolist() == [g.meeting_edge(ev2), meet] and goals.dtype == np.int64
    assert np.isinf(cost[:, 0]).all()  # captured
    t = g._time
    lo = grid.edges[other].length
    want_far = (lo - 25.0) / lo * t[other] + g.time_to(meet)[other]
    assert cost[0, 1] == pytest.approx(want_far, rel=1e-12)
    assert cost[1, 1] == pytest.approx(g.time_to(meet)[other], rel=1e-12)  # nothing left
    assert cost[2, 1] == 0.0 and cost[3, 1] == 0.0
    pos = float(frame.pursuer_pos[4])  # as stored (float32)
    past = (length - pos) / length * t[meet] + g.time_to(meet)[meet]
    assert np.isfinite(past) and cost[4, 1] == pytest.approx(past, rel=1e-12)


def test_a_one_way_evader_is_met_on_its_own_edge(grid, monkeypatch):
    """Where the evader's edge has no reverse its meeting edge is the edge itself, and a
    pursuer on it costs 0 wherever it is on the edge."""
    g = _greedy(grid)
    ev, _ = _head_on(grid)
    meet = g._meet.copy()
    meet[ev] = ev  # as if the street were one-way
    monkeypatch.setattr(g, "_meet", meet)
    frame = _frame(grid, [ev, ev], [5.0, 60.0], [ev], [40.0])
    g.update_times(frame)
    cost, goals = g.costs(frame)
    assert goals.tolist() == [ev] and cost.tolist() == [[0.0], [0.0]]


def _brute_action(net, g, edge, goal):
    """The first of left, straight, right whose edge is on a quickest path to goal."""
    if edge == goal:
        return STRAIGHT
    cands = []
    for a in range(3):
        x = int(net.turn_edge[edge, a])
        if x >= 0:
            cands.append((0.0 if x == goal else g._time[x] + g.time_to(goal)[x], a))
    best = min(c for c, _ in cands)
    return min(a for c, a in cands if c <= best + 1e-9)


def test_next_action_takes_the_first_quickest_turn(grid):
    """Against a brute-force argmin over the three turns (ties to the lowest action), on
    free roads (many ties) and under queues, for every edge toward three goals; and
    STRAIGHT on the goal itself."""
    g = _greedy(grid)
    ties = 0
    for bv in (np.zeros(grid.n_lanes, np.int16), _queues(grid, 5)):
        g.update_times(SimpleNamespace(bv=bv))
        for goal in (0, 40, 90):
            for e in range(grid.n_edges):
                want = _brute_action(grid, g, e, goal)
                assert g.next_action(e, goal) == want, (e, goal)
                turns = {int(x) for x in grid.turn_edge[e] if x >= 0}
                costs = sorted(g._time[x] + g.time_to(goal)[x] for x in turns if x != goal)
                ties += len(costs) > 1 and np.isclose(costs[0], costs[1])
    assert ties > 10  # the tie rule was exercised
    assert g.next_action(7, 7) == STRAIGHT
    # edge 0 as the quickest turn: an edge whose turn into edge 0 is the way to goal 0's
    # successor
    into0 = [e for e in range(grid.n_edges) if 0 in grid.turn_edge[e].tolist()]
    assert into0
    g.update_times(SimpleNamespace(bv=np.zeros(grid.n_lanes, np.int16)))
    for e in into0:
        assert int(grid.turn_edge[e, g.next_action(e, 0)]) == 0


def test_act_steers_every_assigned_pursuer_evader_0_included(grid):
    """Each pursuer with a target (0 included) takes next_action to its spread edge."""
    g = _greedy(grid)
    ev, meet = _head_on(grid)
    g.update_times(SimpleNamespace(bv=np.zeros(grid.n_lanes, np.int16)))
    # two pursuers whose way to the meeting edge starts with a turn (not STRAIGHT, the
    # action of a pursuer without a target)
    far = [e for e in range(grid.n_edges)
           if e not in (ev, meet) and g.next_action(e, meet) != STRAIGHT][:2]  # fmt: skip
    assert len(far) == 2
    frame = _frame(grid, far, [0.0, 0.0], [ev], [10.0])
    d = g.act(frame)
    assert d.targets.tolist() == [0, 0]
    cost, goals = g.costs(frame)
    dest = g.spread(frame, cost, goals, d.targets)
    want = [g.next_action(e, int(x)) for e, x in zip(far, dest, strict=True)]
    assert d.actions.tolist() == want and d.actions.dtype == np.int64
    assert dest.tolist() == [meet, meet] and STRAIGHT not in want


def _spread_case(grid):
    """An evader edge whose head junction has two or more exits with a meeting edge
    other than its own, and pursuers on edges away from all of them."""
    for ev in range(grid.n_edges):
        if grid.reverse_edge[ev] < 0:
            continue
        g0 = int(grid.reverse_edge[ev])
        cover = []
        for x in grid.successors(ev):
            c = int(grid.meeting_edges()[x])
            if c != x and c != g0 and c not in cover:
                cover.append(c)
        if len(cover) >= 2:
            far = [e for e in range(grid.n_edges) if e not in {*cover, g0, ev}]
            return ev, g0, cover, far
    raise AssertionError("no spread case on the grid")


def test_a_third_pursuer_covers_the_cheapest_exit_by_hand(grid):
    """Three pursuers on one evader: the two cheapest go head-on; the third takes the exit
    meeting edge it reaches soonest, at (L - pos) / L x t + time_to(cover)."""
    g = _greedy(grid)
    ev, g0, cover, far = _spread_case(grid)
    frame = _frame(grid, far[:3], [40.0, 10.0, 70.0], [ev], [5.0])
    g.update_times(frame)
    cost, goals = g.costs(frame)
    targets = np.zeros(3, np.int64)
    dest = g.spread(frame, cost, goals, targets)
    order = sorted(range(3), key=lambda i: (cost[i, 0], i))
    assert dest[order[0]] == g0 and dest[order[1]] == g0
    i = order[2]
    pe = far[i]
    length = grid.edges[pe].length
    rest = (length - frame.pursuer_pos[i]) / length * g._time[pe]
    t = {c: rest + g.time_to(c)[pe] for c in cover}
    assert dest[i] == min(cover, key=lambda c: (t[c], c))
    # a third pursuer already on an exit's meeting edge (the two on g0 in front of the
    # evader are the cheapest) takes that exit and so heads for g0, one turn on
    on = cover[-1]
    frame2 = _frame(grid, [g0, g0, on], [1.0, 2.0, 50.0], [ev], [5.0])
    g.update_times(frame2)
    cost2, goals2 = g.costs(frame2)
    assert cost2[:2, 0].tolist() == [0.0, 0.0] and cost2[2, 0] > 0.0
    assert g.spread(frame2, cost2, goals2, targets).tolist() == [g0, g0, g0]


def test_extra_pursuers_pair_with_exits_quickest_pair_first(grid):
    """Two pursuers head-on (on g0, cost 0) and three more: the pairs (time, pursuer,
    exit), time = (L - pos) / L x t_pe + time_to(exit), are taken quickest first, one
    pursuer per exit; one left over drives to g0. Two of the three share an edge at
    different positions, so the nearer the junction takes the quicker exit."""
    g = _greedy(grid)
    ev, g0, cover, far = _spread_case(grid)
    lone = next(e for e in far if e != far[0])
    p_edges = [g0, g0, far[0], far[0], lone]
    p_pos = [1.0, 2.0, 10.0, 0.8 * grid.edges[far[0]].length, 30.0]
    frame = _frame(grid, p_edges, p_pos, [ev], [5.0], bv=_queues(grid, 8))
    g.update_times(frame)
    cost, goals = g.costs(frame)
    dest = g.spread(frame, cost, goals, np.zeros(5, np.int64))
    assert dest[:2].tolist() == [g0, g0]
    pairs = []
    for i in (2, 3, 4):
        pe, pos = p_edges[i], float(frame.pursuer_pos[i])
        length = grid.edges[pe].length
        rest = (length - pos) / length * g._time[pe]
        pairs += [(rest + g.time_to(c)[pe], i, c) for c in cover]
    want = {2: g0, 3: g0, 4: g0}
    used: set[int] = set()
    for _, i, c in sorted(pairs):
        if want[i] == g0 and c not in used and i not in {j for j in want if want[j] != g0}:
            want[i] = c
            used.add(c)
    assert dest[2:].tolist() == [want[2], want[3], want[4]]
    assert dest[3] != dest[2]  # position on the same edge decided between them


def test_no_spread_for_two_pursuers_a_one_way_evader_or_no_target(grid, monkeypatch):
    g = _greedy(grid)
    ev, g0, cover, far = _spread_case(grid)
    frame = _frame(grid, far[:4], [0.0] * 4, [ev], [5.0])
    g.update_times(frame)
    cost, goals = g.costs(frame)
    # two of the four on the evader, the other two without a target
    dest = g.spread(frame, cost, goals, np.array([0, 0, -1, -1]))
    assert dest.tolist() == [g0, g0, -1, -1] and dest.dtype == np.int64
    # a one-way evader edge (meeting edge = its own): everyone drives to it
    meet = g._meet.copy()
    meet[ev] = ev
    monkeypatch.setattr(g, "_meet", meet)
    cost, goals = g.costs(frame)
    assert goals.tolist() == [ev]
    assert g.spread(frame, cost, goals, np.zeros(4, np.int64)).tolist() == [ev] * 4


def test_make_heuristic_builds_each_and_names_the_unknown(grid):
    sc = Scenario.parse("P6-E3")
    r = make_heuristic("random", grid, sc, 5)
    assert isinstance(r, RandomPolicy) and r.scenario is sc
    gi = make_heuristic("greedy", grid, sc)
    assert isinstance(gi, GreedyInterceptor) and gi.network is grid and gi.scenario is sc
    with pytest.raises(ValueError, match=r"unknown heuristic 'nope'; known: random, greedy"):
        make_heuristic("nope", grid, sc)
