"""User networks (--net) as first-class maps: default background, start junctions,
crowded starts on an OSM-like network, and one-line errors for bad starts (issue 11)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from netxml import star_net, write
from typer.testing import CliRunner

import maps
from pepcrl_tools.cli.main import app
from pepcrl_tools.sim import RoadNetwork, Scenario, SimConfig
from pepcrl_tools.sim.network import NetworkError
from pepcrl_tools.sim.world import PursuitWorld

runner = CliRunner()

# netgenerate's random network made like an OSM import: 1-3 lanes per edge, edges down to
# 15 m, turnarounds allowed. With seed 2 the pursuers' corner has one 15 m exit.
OSM_LIKE = [
    "--rand",
    "--rand.iterations=80",
    "--rand.min-distance=15",
    "--rand.max-distance=120",
    "--default.lanenumber=3",
    "--random-lanenumber",
    "--seed=2",
]


@pytest.fixture(scope="module")
def osm_like(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("osm") / "osmlike.net.xml"
    exe = str(maps.sumo_binary("netgenerate"))
    subprocess.run([exe, *OSM_LIKE, f"--output-file={out}"], check=True, capture_output=True)
    return out


def test_the_osm_like_network_is_what_it_should_be(osm_like: Path) -> None:
    net = RoadNetwork.from_file(osm_like)
    lanes = {len(e.lanes) for e in net.edges}
    assert lanes == {1, 2, 3}
    assert any("t" in s.values() for s in net.edge_succ)  # turnarounds
    corner = net.check_corners_connected()[0]
    exits = net.edges_leaving(corner)
    # one exit of about 15 m: 8 pursuers cannot stand on it 8 m apart
    assert len(exits) == 1 and net.edges[exits[0]].length < 20


def test_p8_e5_records_on_it_with_default_options(osm_like: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = runner.invoke(
        app,
        ["record", "--net", str(osm_like), "--scenario", "P8-E5", "--episodes", "1",
         "--max-steps", "40", "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    net = RoadNetwork.from_file(osm_like)
    n_bg = maps.default_background(net)
    assert n_bg > 100
    text = " ".join(res.output.split())
    assert f"background: {n_bg} vehicles, the standard maps' density" in text
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["n_background"] == n_bg and manifest["background_rule"] == "density"
    starts = manifest["starts"]
    assert starts["pursuer"] == net.check_corners_connected()[0]
    assert f"pursuers start at junction '{starts['pursuer']}'" in text


def test_crowded_start_spreads_over_lanes_and_neighbouring_edges(osm_like: Path) -> None:
    net = RoadNetwork.from_file(osm_like)
    world = PursuitWorld(net, Scenario.parse("P8-E5"), SimConfig())
    corner = world.starts.pursuer
    slots = world._p_start
    assert len(slots) == 8 and len(set(slots)) == 8
    exits = set(net.edges_leaving(corner))
    assert any(e in exits for e, _, _ in slots)
    assert any(e not in exits for e, _, _ in slots)  # some on the neighbours' exits
    for e, lane, pos in slots:
        assert lane is not None and 0 <= lane < len(net.edges[e].lanes)
        assert SimConfig().vehicle_length <= pos <= net.edges[e].length
    world.close()


def test_start_junctions_can_be_given(osm_like: Path, tmp_path: Path) -> None:
    net = RoadNetwork.from_file(osm_like)
    p, e = net.check_corners_connected()
    other = next(j for j in net.junctions if j not in (p, e) and net.edges_leaving(j))
    s = net.start_junctions(pursuer=other)
    assert (s.pursuer, s.evader, s.given) == (other, e, (True, False))
    out = tmp_path / "run"
    res = runner.invoke(
        app,
        ["record", "--net", str(osm_like), "--scenario", "P3-E1", "--episodes", "1",
         "--max-steps", "5", "--background", "0", "--pursuer-start", other, "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["starts"]["pursuer"] == other and manifest["starts"]["pursuer_given"]
    assert manifest["sim_config"]["pursuer_start"] == other


def _one_line_error(res, *parts: str) -> str:
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    for part in parts:
        assert part in lines[0], lines[0]
    return lines[0]


def test_unknown_start_junction_is_a_one_line_error(osm_like: Path, tmp_path: Path) -> None:
    res = runner.invoke(
        app,
        ["record", "--net", str(osm_like), "--scenario", "P3-E1", "--evader-start", "nowhere",
         "--out", str(tmp_path / "run")],
    )  # fmt: skip
    line = _one_line_error(res, "evader start 'nowhere' is not a junction", "valid junctions near")
    corner = RoadNetwork.from_file(osm_like).check_corners_connected()[1]
    assert repr(corner) in line  # the default corner is the nearest valid junction
    assert not (tmp_path / "run").exists()


def test_unreachable_start_junction_names_valid_ones_nearby(tmp_path: Path) -> None:
    # a loop A-B-C plus a one-way spur D->A: D has an exit, but not on the main component
    junctions = {"A": (100, 100), "B": (300, 100), "C": (300, 300), "D": (0, 0)}
    edges = ["AB", "BA", "BC", "CB", "CA", "AC", "DA"]
    conns = [("AB", "BC", "l"), ("BC", "CA", "l"), ("CA", "AB", "l"), ("AC", "CB", "r"),
             ("CB", "BA", "r"), ("BA", "AC", "r"), ("DA", "AB", "s")]  # fmt: skip
    path = write(tmp_path, "spur.net.xml", star_net(conns, edges, junctions))
    net = RoadNetwork.from_file(path)
    s = net.start_junctions()  # the default corner D moves to A, 141 m away, and says so
    assert (s.pursuer, s.pursuer_corner) == ("A", "D")
    assert s.to_dict()["pursuer_moved_m"] == pytest.approx(141.4, abs=0.1)
    with pytest.raises(NetworkError, match=r"pursuer start 'D' has no edge leaving it on"):
        net.start_junctions(pursuer="D")
    res = runner.invoke(
        app,
        ["record", "--net", str(path), "--scenario", "P2-E1", "--pursuer-start", "D",
         "--out", str(tmp_path / "run")],
    )  # fmt: skip
    line = _one_line_error(res, "pursuer start 'D'", "valid junctions near it: 'A'")
    assert "'B'" in line and "'C'" in line


def test_default_density_is_the_standard_maps_one() -> None:
    densities = []
    for name in ("grid3x3", "grid4x5", "city"):
        net = RoadNetwork.from_file(maps.net_path(name))
        densities.append(maps.get_spec(name).n_background / maps.lane_km(net))
    assert min(densities) <= maps.BACKGROUND_PER_LANE_KM <= max(densities)
    assert abs(maps.BACKGROUND_PER_LANE_KM - sum(densities) / 3) < 1.0
