"""`pepcrl-tools record`: a greedy episode end to end, and one-line errors for bad input."""

from __future__ import annotations

import json

import pytest
from netxml import star_net, write
from typer.testing import CliRunner

from pepcrl_tools.cli.main import app

runner = CliRunner()


def _record(*args: str):
    return runner.invoke(app, ["record", *args])


def test_record_greedy_grid3x3_episode(tmp_path):
    out = tmp_path / "run"
    res = _record(
        "--map",
        "grid3x3",
        "--scenario",
        "P6-E3",
        "--algo",
        "greedy",
        "--episodes",
        "1",
        "--seed",
        "3",
        "--out",
        str(out),
    )
    assert res.exit_code == 0, res.output
    assert (out / "manifest.json").is_file()
    assert list(out.glob("*.mcap"))
    assert "recorded 1 episodes" in res.output


@pytest.mark.parametrize("flag, full", [((), False), (("--detail", "full"), True)])
def test_record_detail_default_and_full(tmp_path, flag, full):
    """``record`` logs at detail ``agents`` unless told ``--detail full``: BV_t every
    step either way, every background vehicle's position only at ``full``."""
    from recorders import open_run

    out = tmp_path / "run"
    res = _record("--map", "tiny", "--scenario", "P3-E1", "--algo", "greedy", "--episodes",
                  "1", "--max-steps", "8", *flag, "--out", str(out))  # fmt: skip
    assert res.exit_code == 0, res.output
    run = open_run(out)
    ref = run.episodes[0]
    assert ref.sim_config["detail"] == ("full" if full else "agents")
    data = run.load_episode(ref)
    assert data.n_frames == 9 and data.frame(8).bv.size > 0
    xy = data.background_xy
    assert (xy is not None and len(xy) == 9 and xy[8].shape[1] == 2) if full else xy is None


def _assert_one_line_error(res, *needles: str) -> None:
    assert res.exit_code == 2, res.output
    text = res.output.strip()
    assert "Traceback" not in text
    assert len(text.splitlines()) == 1, text
    for n in needles:
        assert n in text, text


@pytest.mark.parametrize(
    "scenario, needle", [("P3-E3", "N > M"), ("P2-E5", "N > M"), ("X", "P<N>-E<M>")]
)
def test_bad_scenarios(tmp_path, scenario, needle):
    res = _record("--map", "tiny", "--scenario", scenario, "--out", str(tmp_path / "r"))
    _assert_one_line_error(res, needle)
    assert not (tmp_path / "r").exists()


def test_unknown_map_and_algorithm(tmp_path):
    _assert_one_line_error(_record("--map", "atlantis", "--out", str(tmp_path / "r")), "atlantis")
    res = _record(
        "--map", "tiny", "--scenario", "P3-E1", "--algo", "magic", "--out", str(tmp_path / "r")
    )
    _assert_one_line_error(res, "unknown algorithm", "magic")


def test_missing_and_malformed_net(tmp_path):
    res = _record("--net", str(tmp_path / "none.net.xml"), "--out", str(tmp_path / "r"))
    _assert_one_line_error(res, "none.net.xml")
    bad = write(tmp_path, "bad.net.xml", "<net><edge id=")
    _assert_one_line_error(_record("--net", str(bad), "--out", str(tmp_path / "r")), "malformed")


def test_no_route_between_corners(tmp_path):
    junctions = {"A": (0, 0), "B": (100, 0), "C": (900, 900), "D": (1000, 900)}
    conns = [("AB", "BA", "t"), ("BA", "AB", "t"), ("CD", "DC", "t"), ("DC", "CD", "t")]
    net = write(tmp_path, "split.net.xml", star_net(conns, ["AB", "BA", "CD", "DC"], junctions))
    res = _record("--net", str(net), "--scenario", "P2-E1", "--out", str(tmp_path / "r"))
    _assert_one_line_error(res, "no route between the start corners")


def test_too_many_background_vehicles(tmp_path):
    res = _record(
        "--map",
        "tiny",
        "--scenario",
        "P3-E1",
        "--background",
        "100000",
        "--out",
        str(tmp_path / "r"),
    )
    _assert_one_line_error(res, "100000 background vehicles exceed")


def test_existing_run_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    args = ("--map", "tiny", "--scenario", "P3-E1", "--episodes", "1", "--out", str(out))
    assert _record(*args).exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    _assert_one_line_error(_record(*args), "already holds a recorded run")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _episodes(run_dir):
    import dataclasses

    import numpy as np

    from recorders import open_run

    run = open_run(run_dir)
    out = []
    for ref in run.episodes:
        data = run.load_episode(ref)
        arrays = {
            f.name: getattr(data, f.name)
            for f in dataclasses.fields(data)
            if isinstance(getattr(data, f.name), np.ndarray)
        }
        out.append((ref.episode_id, ref.seed, ref.steps, ref.success, arrays))
    return out


def test_workers_record_the_same_episodes(tmp_path):
    import numpy as np

    common = (
        "--map",
        "tiny",
        "--scenario",
        "P3-E1",
        "--algo",
        "random",
        "--episodes",
        "4",
        "--seed",
        "5",
        "--max-steps",
        "120",
    )
    assert _record(*common, "--workers", "1", "--out", str(tmp_path / "w1")).exit_code == 0
    assert _record(*common, "--workers", "2", "--out", str(tmp_path / "w2")).exit_code == 0
    one, two = _episodes(tmp_path / "w1"), _episodes(tmp_path / "w2")
    assert [e[:4] for e in one] == [e[:4] for e in two]
    assert len({e[1] for e in one}) == 4  # every episode has its own seed
    for (_, _, _, _, a), (_, _, _, _, b) in zip(one, two, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_console_script_usage_errors_are_one_line(tmp_path):
    import subprocess
    import sys

    def run(*args):
        return subprocess.run(
            [sys.executable, "-m", "pepcrl_tools.cli.main", *args],
            capture_output=True,
            text=True,
            timeout=120,
        )

    for args, needle in [
        (("view", str(tmp_path / "nope")), "does not exist"),
        (("record", "--bogus"), "No such option"),
        (("record", "--map", "nope", "--out", str(tmp_path / "r")), "unknown map"),
    ]:
        res = run(*args)
        assert res.returncode == 2, res
        lines = (res.stdout + res.stderr).strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in lines[0], lines


def test_user_network_multilane_one_way_dead_ends(tmp_path):
    """A random network like an OSM import: multi-lane edges, one-way streets, dead-end
    spurs, internal junction lanes; the corners snap onto the main component."""
    import subprocess

    import maps
    from pepcrl_tools.sim import RoadNetwork

    net = tmp_path / "osm_like.net.xml"
    subprocess.run(
        [
            str(maps.sumo_binary("netgenerate")),
            "--rand",
            "--rand.iterations",
            "80",
            "--seed",
            "5",
            "--default.lanenumber",
            "2",
            "--rand.random-lanenumber",
            "true",
            "--no-turnarounds",
            "true",
            "--bidi-probability",
            "0.7",
            "-o",
            str(net),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    rn = RoadNetwork.from_file(net)
    assert rn.n_lanes > rn.n_edges  # multi-lane edges
    assert not rn.main_component.all()  # dead ends and one-way stubs outside the main component
    assert any(k.startswith(":") for k in rn.internal_to_lane)
    res = _record(
        "--net",
        str(net),
        "--scenario",
        "P4-E2",
        "--algo",
        "greedy",
        "--episodes",
        "1",
        "--background",
        "60",
        "--max-steps",
        "300",
        "--out",
        str(tmp_path / "r"),
    )
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize(
    "item, needle",
    [
        ("dqn.lr", "SECTION.FIELD=VALUE"),
        ("net.lr=1", "unknown section 'net'"),
        ("dqn.alpha=1", "dqn has no field 'alpha'"),
        ("dqn.batch_size=big", "expected an integer"),
        ("dqn.gamma=1.5", "gamma must lie in [0, 1)"),
        ("train.deterministic=maybe", "expected true or false"),
    ],
)
def test_bad_config_overrides(tmp_path, item, needle):
    args = ["--map", "tiny", "--scenario", "P3-E1", "--algo", "pepcrl", "--epochs", "1"]
    res = _record(*args, "--set", item, "--out", str(tmp_path / "r"))
    _assert_one_line_error(res, needle)
    assert not (tmp_path / "r").exists()
    res = _record("--map", "tiny", "--set", "dqn.lr=1e-3", "--out", str(tmp_path / "h"))
    _assert_one_line_error(res, "--set applies to training runs")


def test_config_overrides_reach_the_manifest(tmp_path):
    out = tmp_path / "r"
    res = _record(
        "--map", "tiny", "--scenario", "P3-E1", "--algo", "b-mvp", "--epochs", "1",
        "--max-steps", "20", "--updates-per-epoch", "2",
        "--set", "dqn.lr=0.002", "--set", "dqn.hidden=8,8", "--set", "pn.k=3",
        "--set", "dqn.grad_clip=none", "--out", str(out),
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    manifest = json.loads((out / "manifest.json").read_text())
    dqn = manifest["dqn_config"]
    assert (dqn["lr"], dqn["hidden"], dqn["grad_clip"]) == (0.002, [8, 8], None)
    assert manifest["pn_config"]["k"] == 3
