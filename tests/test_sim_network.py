"""The lane graph, RT, lane codes and the turn table, on hand-written networks."""

from __future__ import annotations

import numpy as np
import pytest
from netxml import star_net, write

from pepcrl_tools.sim.network import LEFT, RIGHT, STRAIGHT, NetworkError, RoadNetwork

FULL = [
    ("AB", "BC", "s"),
    ("AB", "BN", "l"),
    ("AB", "BS", "r"),
    ("AB", "BA", "t"),
    ("CB", "BA", "s"),
    ("CB", "BS", "l"),
    ("CB", "BN", "r"),
    ("NB", "BS", "s"),
    ("NB", "BC", "l"),
    ("NB", "BA", "r"),
    ("SB", "BN", "s"),
    ("SB", "BA", "l"),
    ("SB", "BC", "r"),
    ("BA", "AB", "t"),
    ("BC", "CB", "t"),
    ("BN", "NB", "t"),
    ("BS", "SB", "t"),
]


@pytest.fixture
def star(tmp_path):
    return RoadNetwork.from_file(write(tmp_path, "star.net.xml", star_net(FULL)))


def test_sizes_and_rt(star):
    assert (star.n_junctions, star.n_edges, star.n_lanes) == (5, 8, 8)
    lane = star.lane_index
    expected = np.zeros((8, 8), bool)
    for frm, to, _ in FULL:
        expected[lane[f"{frm}_0"], lane[f"{to}_0"]] = True
    assert (star.rt == expected).all()
    # spot checks by hand: AB leads to BC, BN, BS and (turnaround) BA; never to AB itself
    row = star.rt[lane["AB_0"]]
    assert {star.lanes[j].id for j in np.flatnonzero(row)} == {"BC_0", "BN_0", "BS_0", "BA_0"}
    assert not star.rt[lane["BC_0"], lane["BN_0"]]


def test_lane_code_layout(star):
    codes = star.lane_codes()
    assert star.code_bits == 3  # 8 lanes need 3 bits
    assert codes.shape == (8, 3)
    # lane i is i in binary, most significant bit first
    assert codes[0].tolist() == [0, 0, 0]
    assert codes[5].tolist() == [1, 0, 1]
    assert codes[6].tolist() == [1, 1, 0]
    assert len({tuple(r) for r in codes}) == 8


def test_lane_code_bits_grow_with_lanes(tmp_path):
    net = RoadNetwork.from_file(
        write(
            tmp_path,
            "two.net.xml",
            star_net([("AB", "BA", "t"), ("BA", "AB", "t")], edges=["AB", "BA"]),
        )
    )
    assert net.code_bits == 1
    assert net.lane_codes().tolist() == [[0.0], [1.0]]


def test_turn_table(star):
    e = star.edge_index
    row = star.turn_edge[e["AB"]]
    assert row[LEFT] == e["BN"] and row[STRAIGHT] == e["BC"] and row[RIGHT] == e["BS"]
    row = star.turn_edge[e["SB"]]  # heading north: left is west
    assert row[LEFT] == e["BA"] and row[STRAIGHT] == e["BN"] and row[RIGHT] == e["BC"]


def test_turn_fallback_prefers_left_then_straight_then_right(tmp_path):
    conns = [c for c in FULL if not (c[0] == "AB" and c[2] in ("l", "s"))]
    net = RoadNetwork.from_file(write(tmp_path, "t.net.xml", star_net(conns)))
    e = net.edge_index
    # left and straight missing: both fall back to the first available, right; never the U-turn
    assert net.turn_edge[e["AB"]].tolist() == [e["BS"]] * 3
    conns = [c for c in FULL if not (c[0] == "AB" and c[2] == "l")]
    net = RoadNetwork.from_file(write(tmp_path, "t2.net.xml", star_net(conns)))
    assert net.turn_edge[net.edge_index["AB"]].tolist() == [e["BC"], e["BC"], e["BS"]]


def test_two_exits_of_one_class_are_both_reachable(tmp_path):
    """A right 'r' and a sharp right 'R' (irregular and imported networks have them): the
    sharper keeps 'right', the other takes 'straight', and shortest paths use both."""
    conns = [("AB", "BN", "r"), ("AB", "BS", "R"), ("NB", "BA", "l"), ("NB", "BS", "L")]
    conns += [(x, y, "t") for x, y in (("BA", "AB"), ("BN", "NB"), ("BS", "SB"))]
    conns += [("SB", "BA", "r"), ("SB", "BN", "s")]
    edges = ["AB", "BA", "BN", "NB", "BS", "SB"]
    net = RoadNetwork.from_file(write(tmp_path, "rr.net.xml", star_net(conns, edges=edges)))
    e = net.edge_index
    assert net.turn_edge[e["AB"]].tolist() == [e["BN"], e["BN"], e["BS"]]
    # two lefts: the sharper keeps 'left', the other takes 'straight'; right falls back
    assert net.turn_edge[e["NB"]].tolist() == [e["BS"], e["BA"], e["BS"]]
    assert np.isfinite(net.dist_from(e["AB"])[e["BS"]])
    assert net.dist_from(e["AB"])[e["BS"]] == 0.0


def test_three_exits_with_a_shared_class(tmp_path):
    conns = [("AB", "BN", "l"), ("AB", "BS", "r"), ("AB", "BC", "R")]
    conns += [(x, y, "t") for x, y in (("BN", "NB"), ("BS", "SB"), ("BC", "CB"), ("BA", "AB"))]
    conns += [("NB", "BA", "r"), ("SB", "BA", "l"), ("CB", "BA", "s")]
    net = RoadNetwork.from_file(write(tmp_path, "lrr.net.xml", star_net(conns)))
    e = net.edge_index
    assert net.turn_edge[e["AB"]].tolist() == [e["BN"], e["BS"], e["BC"]]


def test_distances_follow_the_turn_table(tmp_path):
    """A U-turn SUMO allows but no action takes (another exit exists) is not a path."""
    conns = [c for c in FULL] + [("AB", "BA", "t")]
    net = RoadNetwork.from_file(write(tmp_path, "u.net.xml", star_net(conns)))
    e = net.edge_index
    assert net.edge_succ[e["AB"]][e["BA"]] == "t"
    assert e["BA"] not in net.turn_edge[e["AB"]].tolist()
    assert net.dist_from(e["AB"])[e["BA"]] > 0.0  # not reached by the U-turn at B


def test_dead_end_falls_back_to_turnaround(star):
    e = star.edge_index
    # BA ends at A, a dead end with only the turnaround back onto AB
    assert star.turn_edge[e["BA"]].tolist() == [e["AB"]] * 3
    assert star.successors(e["BA"]) == [e["AB"]]
    assert e["BA"] not in star.successors(e["AB"])  # no U-turn where another turn exists


def test_reverse_edges_and_distances(star):
    e = star.edge_index
    assert star.reverse_edge[e["AB"]] == e["BA"]
    d = star.dist_from(e["AB"])
    assert d[e["BC"]] == 0.0  # the next edge starts where AB ends
    assert d[e["CB"]] == pytest.approx(100.0)  # via BC (100 m), then the turnaround at C


def test_disconnected_corners_are_rejected(tmp_path):
    junctions = {"A": (0, 0), "B": (100, 0), "C": (900, 900), "D": (1000, 900)}
    conns = [("AB", "BA", "t"), ("BA", "AB", "t"), ("CD", "DC", "t"), ("DC", "CD", "t")]
    text = star_net(conns, edges=["AB", "BA", "CD", "DC"], junctions=junctions)
    net = RoadNetwork.from_file(write(tmp_path, "split.net.xml", text))
    with pytest.raises(NetworkError, match="no route between the start corners"):
        net.check_corners_connected()


@pytest.mark.parametrize(
    "text, match",
    [
        ("<net><edge", "malformed"),
        ("<routes/>", "not a SUMO network"),
        ("<net></net>", "no drivable"),
    ],
)
def test_bad_network_files(tmp_path, text, match):
    with pytest.raises(NetworkError, match=match):
        RoadNetwork.from_file(write(tmp_path, "bad.net.xml", text))


def test_missing_file(tmp_path):
    with pytest.raises(NetworkError, match="not found"):
        RoadNetwork.from_file(tmp_path / "nope.net.xml")


def test_corner_on_a_dead_end_spur_moves_to_the_main_component(tmp_path):
    # a two-way loop A-B-C-A plus a one-way spur D->A from the far lower-left corner D
    junctions = {"A": (100, 100), "B": (300, 100), "C": (300, 300), "D": (0, 0)}
    edges = ["AB", "BA", "BC", "CB", "CA", "AC", "DA"]
    conns = [
        ("AB", "BC", "l"),
        ("BC", "CA", "l"),
        ("CA", "AB", "l"),
        ("AC", "CB", "r"),
        ("CB", "BA", "r"),
        ("BA", "AC", "r"),
        ("DA", "AB", "s"),
    ]
    net = RoadNetwork.from_file(write(tmp_path, "spur.net.xml", star_net(conns, edges, junctions)))
    assert net.start_corners()[0] == "D"  # the geometric corner is the spur's end
    assert not net.main_component[net.edge_index["DA"]]
    assert net.check_corners_connected() == ("A", "C")  # moved to the nearest loop junction
