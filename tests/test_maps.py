"""The standard maps: their sizes, byte-identical rebuilds, name resolution and the CLI."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from typer.testing import CliRunner

import maps
from pepcrl_tools.cli.main import app
from pepcrl_tools.sim.network import NetworkError, RoadNetwork

# name: (junctions, directed edges, lanes)
EXPECTED_SIZES = {
    "grid3x3": (16, 48, 48),
    "grid4x5": (30, 98, 98),
    "tiny": (9, 24, 24),
}


def _net(name: str) -> RoadNetwork:
    return RoadNetwork.from_file(maps.net_path(name))


def test_map_names_and_files() -> None:
    assert set(maps.MAP_NAMES) == {"grid3x3", "grid4x5", "city", "tiny"}
    for name in maps.MAP_NAMES:
        assert maps.net_path(name).is_file(), name
        assert maps.net_path(name).name == f"{name}.net.xml"


@pytest.mark.parametrize("name", sorted(EXPECTED_SIZES))
def test_grid_sizes(name: str) -> None:
    net = _net(name)
    assert (net.n_junctions, net.n_edges, net.n_lanes) == EXPECTED_SIZES[name]
    assert net.main_component.all()
    assert set(net.junction_types) == {"traffic_light"}
    assert {ln.speed for ln in net.lanes} == {20.0}
    # one lane each way, no turnarounds: every edge has its reverse and no 't' turn
    assert (net.reverse_edge >= 0).all()
    assert all(d != "t" for succ in net.edge_succ for d in succ.values())


def test_grid_block_lengths() -> None:
    for name in EXPECTED_SIZES:
        spec = maps.get_spec(name)
        xy = _net(name).junction_xy
        xs = sorted({round(x, 2) for x in xy[:, 0]})
        steps = {round(b - a, 2) for a, b in zip(xs, xs[1:], strict=False)}
        assert steps == {spec.block_length}, name


def test_city_size_and_mix() -> None:
    net = _net("city")
    assert net.n_junctions == 46
    assert 100 <= net.n_edges <= 115
    assert net.main_component.all()
    types = Counter(net.junction_types)
    assert types["traffic_light"] > 0 and types["priority"] > 0
    speeds = [ln.speed for ln in net.lanes]
    assert min(speeds) == pytest.approx(13.89) and max(speeds) == pytest.approx(27.78)
    assert len(set(speeds)) >= 3
    assert maps.get_spec("city").block_length is None
    # a downtown: dead ends (turnarounds there and only there), mostly two-way streets
    # with a few one-way ones, traffic lights and priority junctions
    dead = set(net.dead_ends())
    assert len(dead) >= 8
    assert types["traffic_light"] >= 5 and types["priority"] >= 20
    turn_at = {net.edges[e].to_node for e, s in enumerate(net.edge_succ) if "t" in s.values()}
    assert turn_at == dead
    assert 1 <= int((net.reverse_edge < 0).sum()) <= 10
    # one speed limit per street
    for i, e in enumerate(net.edges):
        j = int(net.reverse_edge[i])
        if j >= 0:
            assert net.edges[j].speed == e.speed, e.id


def test_city_patch_matches_its_derivation(tmp_path: Path) -> None:
    """city.patch.edg.xml and the recipe's tls.set are what city_search derives."""
    from maps import city_search

    seed = int(dict(maps.get_spec("city").netgenerate)["seed"])
    cut = city_search.cut(seed)
    assert cut is not None
    city_search.write_patch(cut, tmp_path / "patch.edg.xml")
    committed = maps.MAPS_DIR / city_search.PATCH_FILE
    assert (tmp_path / "patch.edg.xml").read_bytes() == committed.read_bytes()
    assert ",".join(cut.tls) == dict(maps.get_spec("city").netconvert)["tls.set"]


def test_background_counts() -> None:
    counts = {name: maps.get_spec(name).n_background for name in maps.MAP_NAMES}
    assert counts["grid3x3"] == 240
    assert counts["grid4x5"] == 500
    assert counts["city"] == 300
    assert 10 <= counts["tiny"] <= 20


@pytest.mark.parametrize(
    "name",
    ["tiny", "grid3x3", "grid4x5", "city"],  # netgenerate takes well under a second each
)
def test_rebuild_is_byte_identical(name: str, tmp_path: Path) -> None:
    (built,) = maps.build([name], out_dir=tmp_path)
    assert built == tmp_path / f"{name}.net.xml"
    assert built.read_bytes() == maps.net_path(name).read_bytes()


def test_committed_header_has_no_timestamp() -> None:
    for name in maps.MAP_NAMES:
        head = maps.net_path(name).read_bytes()[:2000]
        assert b"generated on" not in head
        assert f"map '{name}'".encode() in head


def test_unknown_map_name() -> None:
    with pytest.raises(NetworkError, match=r"unknown map 'nowhere'; known maps: grid3x3"):
        maps.get_spec("nowhere")
    with pytest.raises(NetworkError, match="unknown map 'nowhere'"):
        maps.build(["nowhere"])
    with pytest.raises(NetworkError, match="unknown map 'nowhere'"):
        maps.resolve("nowhere")


def test_resolve(tmp_path: Path) -> None:
    path, n_bg, name = maps.resolve("tiny")
    assert (path, n_bg, name) == (maps.net_path("tiny"), maps.get_spec("tiny").n_background, "tiny")

    own = tmp_path / "downtown.net.xml"
    own.write_bytes(maps.net_path("tiny").read_bytes())
    assert maps.resolve(str(own)) == (own, None, "downtown")

    with pytest.raises(NetworkError, match="not found") as missing:
        maps.resolve(str(tmp_path / "absent.net.xml"))
    assert "\n" not in str(missing.value)

    other = tmp_path / "routes.rou.xml"
    other.write_text("<routes/>")
    with pytest.raises(NetworkError, match="not a SUMO network file"):
        maps.resolve(str(other))


def test_netgenerate_is_found_in_the_wheel() -> None:
    exe = maps.sumo_binary("netgenerate")
    assert exe.is_file()
    with pytest.raises(maps.MapBuildError, match="not found"):
        maps.sumo_binary("no-such-sumo-tool")


runner = CliRunner()


def test_cli_maps_list() -> None:
    result = runner.invoke(app, ["maps", "list"], terminal_width=200)
    assert result.exit_code == 0, result.output
    for name in maps.MAP_NAMES:
        assert name in result.output
    rows = {line.split()[0]: line.split() for line in result.output.splitlines() if line.split()}
    # map, junctions, dead ends, edges, lanes, m/s, block m, background, junction types...
    assert rows["grid3x3"][:8] == ["grid3x3", "16", "0", "48", "48", "20", "500", "240"]
    assert rows["grid4x5"][:8] == ["grid4x5", "30", "0", "98", "98", "20", "400", "500"]
    city = RoadNetwork.from_file(maps.net_path("city"))
    assert rows["city"][1:4] == ["46", str(len(city.dead_ends())), str(city.n_edges)]
    assert int(rows["city"][2]) >= 8 and 100 <= int(rows["city"][3]) <= 115
    assert rows["city"][6:8] == ["-", "300"]


def test_cli_maps_build_out_and_check(tmp_path: Path) -> None:
    result = runner.invoke(app, ["maps", "build", "tiny", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "tiny.net.xml").read_bytes() == maps.net_path("tiny").read_bytes()

    result = runner.invoke(app, ["maps", "build", "--check", "tiny"])
    assert result.exit_code == 0, result.output
    assert "tiny: identical" in result.output


def test_cli_maps_build_unknown() -> None:
    result = runner.invoke(app, ["maps", "build", "nowhere"])
    assert result.exit_code == 2
    assert "unknown map 'nowhere'" in result.output
