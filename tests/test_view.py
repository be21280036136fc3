"""`pepcrl-tools view`: a recorded episode as a Rerun recording, checked by reading it back.

The .rrd files are read back with the SDK's ``rerun.chunk.RrdReader`` and checked with
the ``rerun`` CLI (``rrd stats``, ``rrd verify``, ``mcap convert``). Rerun analytics
are turned off once per session, before any CLI call, so nothing waits on the network.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

import maps
from analysis.rerun_view import EpisodeInfo, episode_to_rerun
from pepcrl_tools.cli.main import app
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.testing.frames import summarize, synthetic_frames
from pepcrl_tools.testing.rerun_episode import synthetic_episode
from recorders import LogWriter, map_sha256, open_run

RERUN = Path(sys.executable).with_name("rerun")
runner = CliRunner()


# ----------------------------------------------------------------------------- helpers
@pytest.fixture(scope="session", autouse=True)
def _rerun_analytics_off() -> None:
    if RERUN.exists():
        subprocess.run([str(RERUN), "analytics", "disable"], capture_output=True, timeout=60)


def rrd_entities(path: Path) -> dict[str, dict]:
    """entity path -> {temporal rows, static rows, timelines, components} from an .rrd."""
    from rerun.chunk import RrdReader

    out: dict[str, dict] = defaultdict(
        lambda: {"rows": 0, "static_rows": 0, "timelines": set(), "components": set()}
    )
    for chunk in RrdReader(path).stream().to_chunks():
        e = out[chunk.entity_path]
        e["static_rows" if chunk.is_static else "rows"] += chunk.num_rows
        e["timelines"].update(chunk.timeline_names)
        for f in chunk.to_record_batch().schema:
            comp = (f.metadata or {}).get(b"rerun:component")
            if comp:
                e["components"].add(comp.decode())
    return dict(out)


def rrd_column(path: Path, entity: str, component: str) -> list:
    """The temporal values of one component, in step order (a list per row)."""
    from rerun.chunk import RrdReader

    rows: list[tuple[int, object]] = []
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        names = rb.schema.names
        step = rb.column(names.index("step")).to_pylist()
        for i, f in enumerate(rb.schema):
            if (f.metadata or {}).get(b"rerun:component", b"").decode() == component:
                rows.extend(zip(step, rb.column(i).to_pylist(), strict=True))
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


def invoke(*args: str):
    result = runner.invoke(app, list(args))
    return result


def run_cli(*args: str, timeout: int = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(RERUN), *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two greedy episodes on the tiny map, recorded by `pepcrl-tools record` at detail
    full (the background vehicles' positions too)."""
    out = tmp_path_factory.mktemp("view") / "run"
    result = invoke(
        "record",
        "--detail",
        "full",
        "--map",
        "tiny",
        "--scenario",
        "P3-E1",
        "--algo",
        "greedy",
        "--episodes",
        "2",
        "--seed",
        "1",
        "--out",
        str(out),
    )
    assert result.exit_code == 0, result.output
    return out


def _write_synthetic_log(
    path: Path,
    *,
    net_xml: bytes | None,
    episodes: int = 2,
    steps: int = 30,
    kind: str = "eval",
    n_lanes: int,
    updates: int = 0,
    policy: bool = False,
) -> None:
    with path.open("wb") as fh:
        w = LogWriter(fh, net_xml=net_xml, run_id="synthetic")
        for k in range(episodes):
            ep = w.begin_episode(
                {
                    "run_id": "synthetic",
                    "episode_id": k,
                    "seed": k,
                    "map_name": "tiny",
                    "map_sha256": map_sha256(net_xml or b""),
                    "scenario": "P3-E1",
                    "algo": "pepcrl" if updates else "greedy",
                    "kind": kind,
                    "epoch": 0 if kind == "train" else -1,
                }
            )
            frames = list(
                synthetic_frames(n_pursuers=3, n_evaders=1, n_lanes=n_lanes, steps=steps, seed=k)
            )
            rng = np.random.default_rng(k)
            for f in frames:
                if policy:
                    att = rng.random((3, 1)).astype(np.float32)
                    q = rng.normal(size=(3, 3)).astype(np.float32)
                    ep.write_step(f, q_values=q, attention=att / att.sum(axis=1, keepdims=True))
                else:
                    ep.write_step(f)
            ep.end(summarize(frames))
            for u in range(updates):
                for agent in range(3):
                    g = 20 + u
                    rng = np.random.default_rng(u * 10 + agent)
                    scores = rng.random(g).astype(np.float32)
                    w.write_update(
                        update=u,
                        agent=agent,
                        epoch=0,
                        pn_scores=scores,
                        sampling_probs=scores / scores.sum(),
                        chosen_ids=rng.integers(0, g, 8),
                        beta=0.01 + 0.1 * u,
                        is_weights=np.ones(8, np.float32),
                        dqn_loss=1.0 / (u + 1),
                        epsilon=0.1,
                    )
        w.close()


@pytest.fixture(scope="module")
def tiny_net() -> tuple[bytes, RoadNetwork]:
    path, _, _ = maps.resolve("tiny")
    data = Path(path).read_bytes()
    return data, RoadNetwork.from_bytes(data)


# ------------------------------------------------------------------ 1. entities & rows
EXPECTED_TEMPORAL = [
    "/map/congestion",
    "/map/congested",
    "/vehicles/pursuers",
    "/vehicles/evaders",
    "/vehicles/background",
    "/vehicles/trails",
    "/targets/lines",
    "/events/captures",
    "/series/reward",
    "/series/return",
    "/series/distance",
    "/series/captured",
    "/series/congested_lanes",
]
EXPECTED_STATIC = ["/map/roads", "/map/junctions", "/attention/none", "/episode/info"]


def test_view_save_holds_map_vehicles_targets_attention_series(recorded: Path, tmp_path: Path):
    out = tmp_path / "ep.rrd"
    result = invoke("view", str(recorded), "--save", str(out))
    assert result.exit_code == 0, result.output
    assert "saved" in result.output and out.is_file()

    run = open_run(recorded)
    ref = run.episodes[0]
    t1 = run.load_episode(ref).n_frames
    ents = rrd_entities(out)
    for path in EXPECTED_TEMPORAL:
        assert path in ents, f"{path} missing; have {sorted(ents)}"
        assert ents[path]["rows"] == t1, (path, ents[path]["rows"], t1)
        assert {"step", "sim_time"} <= ents[path]["timelines"], path
    for path in EXPECTED_STATIC:
        assert ents[path]["static_rows"] >= 1, path
    assert ents["/events/log"]["rows"] == 2 + len(ref.captures)  # start, captures, end
    assert "LineStrips2D:strips" in ents["/map/roads"]["components"]
    assert "LineStrips2D:colors" in ents["/map/congestion"]["components"]
    assert "Points2D:positions" in ents["/vehicles/pursuers"]["components"]
    assert "Scalars:scalars" in ents["/series/reward"]["components"]

    stats = run_cli("rrd", "stats", str(out))
    assert stats.returncode == 0, stats.stderr
    assert "/vehicles/pursuers" in stats.stdout


def test_saved_rrd_verifies_and_embeds_blueprint(recorded: Path, tmp_path: Path):
    from rerun.chunk import RrdReader

    out = tmp_path / "ep1.rrd"
    result = invoke("view", str(recorded), "--episode", "1", "--save", str(out))
    assert result.exit_code == 0, result.output
    verify = run_cli("rrd", "verify", str(out))
    assert verify.returncode == 0, verify.stdout + verify.stderr
    assert "without error" in verify.stdout + verify.stderr
    reader = RrdReader(out)
    assert len(reader.recordings()) == 1
    blueprints = reader.blueprints()
    assert len(blueprints) == 1
    paths = {c.entity_path for c in reader.stream(store=blueprints[0]).to_chunks()}
    views = [p for p in paths if p.startswith("/view/")]
    assert len(views) >= 5, sorted(paths)  # map, series tabs, attention, log, info


def test_vehicle_trail_and_target_geometry(recorded: Path, tmp_path: Path):
    out = tmp_path / "ep.rrd"
    assert invoke("view", str(recorded), "--save", str(out)).exit_code == 0
    run = open_run(recorded)
    ep = run.load_episode(run.episodes[0])
    pursuers = rrd_column(out, "/vehicles/pursuers", "Points2D:positions")
    np.testing.assert_allclose(np.array(pursuers[-1]), ep.pursuer_xy[-1], atol=1e-4)
    trails = rrd_column(out, "/vehicles/trails", "LineStrips2D:strips")
    last = trails[-1]
    assert len(last) == ep.pursuer_xy.shape[1]
    for k, strip in enumerate(last):
        strip = np.array(strip)
        np.testing.assert_allclose(strip[0], ep.pursuer_xy[0, k], atol=1e-4)
        np.testing.assert_allclose(strip[-1], ep.pursuer_xy[-1, k], atol=1e-4)
    targets = rrd_column(out, "/targets/lines", "LineStrips2D:strips")
    t = int(np.flatnonzero((ep.pursuer_target >= 0).any(axis=1))[0])
    k = int(np.flatnonzero(ep.pursuer_target[t] >= 0)[0])
    seg = np.array(targets[t][0])
    np.testing.assert_allclose(seg[0], ep.pursuer_xy[t, k], atol=1e-4)
    np.testing.assert_allclose(seg[1], ep.evader_xy[t, ep.pursuer_target[t, k]], atol=1e-4)
    # congestion colours follow BV: a lane above 10 is red
    colors = rrd_column(out, "/map/congestion", "LineStrips2D:colors")
    assert len(colors[0]) == ep.bv.shape[1]


def test_attention_q_values_and_detail_agents(tiny_net, tmp_path: Path):
    _, net = tiny_net
    ep, ref = synthetic_episode(net, n_pursuers=3, n_evaders=2, steps=40, with_policy_outputs=True)
    out = tmp_path / "policy.rrd"
    stats, _, _ = episode_to_rerun(net, ep, EpisodeInfo.from_ref(ref), path=out, detail="agents")
    ents = rrd_entities(out)
    assert "/attention/none" not in ents
    for path in [
        "/attention/W_g",
        "/attention/P0",
        "/attention/P2",
        "/series/q/P0",
        "/series/q/P2",
    ]:
        assert ents[path]["rows"] == 41, path
    assert "/vehicles/background" not in ents  # detail=agents
    w = rrd_column(out, "/attention/W_g", "Tensor:data")
    assert w[5][0]["shape"] == [3, 2]
    np.testing.assert_allclose(w[5][0]["buffer"], ep.attention[5].ravel(), rtol=1e-6)
    bars = rrd_column(out, "/attention/P1", "BarChart:values")
    np.testing.assert_allclose(bars[7][0]["buffer"], ep.attention[7, 1], rtol=1e-6)
    q = rrd_column(out, "/series/q/P1", "Scalars:scalars")
    np.testing.assert_allclose(q[3], ep.q_values[3, 1], rtol=1e-6)
    assert stats.has_attention and stats.has_q_values


def test_congested_lanes_stand_out(tiny_net, tmp_path: Path):
    _, net = tiny_net
    ep, ref = synthetic_episode(net, steps=30, seed=3)
    out = tmp_path / "jam.rrd"
    episode_to_rerun(net, ep, EpisodeInfo.from_ref(ref), path=out)
    jams = ep.bv > 10
    assert jams.any()
    strips = rrd_column(out, "/map/congested", "LineStrips2D:strips")
    labels = rrd_column(out, "/map/congested", "LineStrips2D:labels")
    assert [len(r) for r in strips] == jams.sum(axis=1).tolist()
    t = int(np.flatnonzero(jams.any(axis=1))[0])
    lane = int(np.flatnonzero(jams[t])[0])
    np.testing.assert_allclose(np.array(strips[t][0]), net.lanes[lane].shape, atol=1e-4)
    assert labels[t][0] == f"{net.lanes[lane].id}: {ep.bv[t, lane]}"
    colors = rrd_column(out, "/map/congestion", "LineStrips2D:colors")
    radii = rrd_column(out, "/map/congestion", "LineStrips2D:radii")
    calm = int(np.flatnonzero(~jams[t])[0])
    assert radii[t][lane] < radii[t][calm] < 0  # wider (screen points are negative)
    assert colors[t][lane] != colors[t][calm]


def test_logged_attention_and_q_values_through_the_reader(tiny_net, tmp_path: Path):
    data, net = tiny_net
    log = tmp_path / "policy.mcap"
    _write_synthetic_log(log, net_xml=data, episodes=1, n_lanes=net.n_lanes, policy=True)
    out = tmp_path / "policy.rrd"
    result = invoke("view", str(log), "--save", str(out))
    assert result.exit_code == 0, result.output
    ep = open_run(log).load_episode(0)
    ents = rrd_entities(out)
    assert "/attention/none" not in ents
    for path in ("/attention/W_g", "/attention/P0", "/series/q/P0", "/series/q/P2"):
        assert ents[path]["rows"] == ep.n_frames, path
    q = rrd_column(out, "/series/q/P2", "Scalars:scalars")
    np.testing.assert_allclose(q[4], ep.q_values[4, 2], rtol=1e-6)


def test_training_file_shows_pn_scores_sampling_and_chosen(tiny_net, tmp_path: Path):
    data, net = tiny_net
    log = tmp_path / "train.mcap"
    _write_synthetic_log(
        log, net_xml=data, episodes=1, kind="train", n_lanes=net.n_lanes, updates=4
    )
    out = tmp_path / "train.rrd"
    result = invoke("view", str(log), "--save", str(out))
    assert result.exit_code == 0, result.output
    assert "12 learner updates" in result.output
    ents = rrd_entities(out)
    for a in range(3):
        for name in ("pn_scores", "sampling_probs", "chosen", "beta", "dqn_loss"):
            path = f"/training/P{a}/{name}"
            bars = name in ("pn_scores", "sampling_probs", "chosen")
            # the bar charts also hold the last update at the episode's first step, so
            # the default `step` timeline shows them
            assert ents[path]["rows"] == 4 + bars, path
            assert "update" in ents[path]["timelines"]
            assert ("step" in ents[path]["timelines"]) == bars
    scores = rrd_column_update(out, "/training/P1/pn_scores")
    assert scores[2][0]["shape"] == [22]


def test_training_bars_are_binned_and_thinned(tmp_path: Path):
    import rerun as rr

    from analysis.rerun_view import EpisodeLogger, _bin

    np.testing.assert_allclose(_bin(np.arange(7.0), 3, "mean"), [1.0, 4.0, 6.0])
    np.testing.assert_allclose(_bin(np.arange(7.0), 3, "sum"), [3.0, 12.0, 6.0])
    records = [
        SimpleNamespace(
            update=u,
            agent=0,
            pn_scores=np.arange(100, dtype=np.float32),
            sampling_probs=np.full(100, 0.01, np.float32),
            chosen_ids=np.array([0, 1, 2, 99]),
            beta=0.1,
            dqn_loss=1.0,
            epsilon=0.1,
        )
        for u in range(9)
    ]
    out = tmp_path / "bins.rrd"
    rec = rr.RecordingStream("pepcrl-tools-test")
    rec.save(out)
    logger = EpisodeLogger(rec)
    assert logger.log_updates(records, max_bars=10, max_charts=3) == 9
    rec.flush()
    rec.disconnect()
    ents = rrd_entities(out)
    assert ents["/training/P0/pn_scores"]["rows"] == 3 + 1  # updates 0, 4, 8; 8 at step 0
    assert ents["/training/P0/beta"]["rows"] == 9
    scores = rrd_column_update(out, "/training/P0/pn_scores")
    assert scores[0][0]["shape"] == [10]
    np.testing.assert_allclose(scores[0][0]["buffer"], np.arange(10) * 10 + 4.5)
    probs = rrd_column_update(out, "/training/P0/sampling_probs")
    np.testing.assert_allclose(probs[0][0]["buffer"], np.full(10, 0.1), rtol=1e-5)
    chosen = rrd_column_update(out, "/training/P0/chosen")
    assert chosen[0][0]["buffer"] == [3.0] + [0.0] * 8 + [1.0]
    assert ents["/training/about"]["static_rows"] == 1


@pytest.mark.slow
def test_recorded_pepcrl_training_run(tmp_path: Path):
    run_dir = tmp_path / "train"
    rec = invoke(
        "record", "--map", "tiny", "--scenario", "P3-E1", "--algo", "pepcrl",
        "--epochs", "2", "--seed", "1", "--out", str(run_dir),
    )  # fmt: skip
    assert rec.exit_code == 0, rec.output
    run = open_run(run_dir)
    with_updates = {u.file for u in run.updates()}
    ref = next(e for e in run.episodes if e.file in with_updates)
    out = tmp_path / "train.rrd"
    result = invoke("view", str(run_dir), "--episode", str(ref.episode_id), "--save", str(out))
    assert result.exit_code == 0, result.output
    ents = rrd_entities(out)
    assert ents["/attention/W_g"]["rows"] == run.load_episode(ref).n_frames
    assert any(p.startswith("/training/P0/") for p in ents)
    assert run_cli("rrd", "verify", str(out)).returncode == 0


def rrd_column_update(path: Path, entity: str) -> list:
    from rerun.chunk import RrdReader

    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.entity_path == entity and not chunk.is_static:
            rb = chunk.to_record_batch()
            for i, f in enumerate(rb.schema):
                if (f.metadata or {}).get(b"rerun:component") == b"BarChart:values":
                    return rb.column(i).to_pylist()
    return []


# --------------------------------------------------------------------------- 3. MCAP
def test_our_mcap_opens_in_rerun_mcap_importer(recorded: Path, tmp_path: Path):
    mcap = sorted(recorded.glob("*.mcap"))[0]
    out = tmp_path / "imported.rrd"
    conv = run_cli("mcap", "convert", str(mcap), "-o", str(out))
    assert conv.returncode == 0, conv.stderr
    ents = rrd_entities(out)
    for topic in ("/episode/meta", "/episode/step", "/episode/summary"):
        assert topic in ents, sorted(ents)
    assert any(c.startswith("pepcrl.log.Step") for c in ents["/episode/step"]["components"])


# ------------------------------------------------------------------------ 5. errors
def _one_line_error(result, needle: str) -> None:
    assert result.exit_code == 2, result.output
    text = (result.output or "").strip()
    assert "Traceback" not in text
    assert needle in text, text
    assert len(text.splitlines()) == 1, text


def test_missing_episode_is_one_line_exit_2(recorded: Path, tmp_path: Path):
    result = invoke("view", str(recorded), "--episode", "7", "--save", str(tmp_path / "x.rrd"))
    _one_line_error(result, "no complete episode 7")
    assert not (tmp_path / "x.rrd").exists()


def test_truncated_file_uses_complete_episodes(tiny_net, tmp_path: Path):
    data, net = tiny_net
    log = tmp_path / "full.mcap"
    _write_synthetic_log(log, net_xml=data, episodes=2, n_lanes=net.n_lanes)
    raw = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    # keep the first episode and part of the second: drop the last 40 % of the file
    cut.write_bytes(raw[: int(len(raw) * 0.6)])
    run = open_run(cut)
    assert [e.episode_id for e in run.episodes] == [0]
    ok = invoke("view", str(cut), "--save", str(tmp_path / "ok.rrd"))
    assert ok.exit_code == 0, ok.output
    assert (tmp_path / "ok.rrd").is_file()
    missing = invoke("view", str(cut), "--episode", "1", "--save", str(tmp_path / "no.rrd"))
    _one_line_error(missing, "no complete episode 1")


def test_recorded_file_cut_inside_episode_1(recorded: Path, tmp_path: Path):
    raw = sorted(recorded.glob("*.mcap"))[0].read_bytes()
    cut = tmp_path / "cut.mcap"
    for size in range(len(raw) // 2, len(raw), 1000):  # first cut that loses episode 1 only
        cut.write_bytes(raw[:size])
        run = open_run(cut)
        if [e.episode_id for e in run.episodes] == [0] and any(
            "partial episode 1" in p for p in run.problems
        ):
            break
    else:
        pytest.skip("no cut point inside episode 1")
    ok = invoke("view", str(cut), "--save", str(tmp_path / "ok.rrd"))
    assert ok.exit_code == 0, ok.output
    assert "partial episode 1" in ok.output  # the dropped episode is named
    missing = invoke("view", str(cut), "--episode", "1", "--save", str(tmp_path / "no.rrd"))
    _one_line_error(missing, "no complete episode 1")


def test_file_cut_inside_its_first_episode_is_one_line_exit_2(tiny_net, tmp_path: Path):
    data, net = tiny_net
    log = tmp_path / "full.mcap"
    _write_synthetic_log(log, net_xml=data, episodes=1, n_lanes=net.n_lanes)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[: len(data) + 2000])
    result = invoke("view", str(cut), "--save", str(tmp_path / "x.rrd"))
    _one_line_error(result, "no complete episode")


def test_file_without_map_is_one_line_exit_2(tmp_path: Path):
    log = tmp_path / "nomap.mcap"
    _write_synthetic_log(log, net_xml=None, episodes=1, n_lanes=24)
    result = invoke("view", str(log), "--save", str(tmp_path / "x.rrd"))
    _one_line_error(result, "net.xml")


def test_bad_sink_options_are_one_line_exit_2(recorded: Path, tmp_path: Path):
    both = invoke("view", str(recorded), "--save", str(tmp_path / "a.rrd"), "--spawn")
    _one_line_error(both, "choose one of")
    wrong = invoke("view", str(recorded), "--save", str(tmp_path / "a.txt"))
    _one_line_error(wrong, "must end in .rrd")


def test_default_output_name(recorded: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.chdir(tmp_path)
    result = invoke("view", str(recorded), "--episode", "1")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "run-ep1.rrd").is_file()


# ------------------------------------------------------------------------- 4. bench
def test_bench_view_small(tmp_path: Path):
    from pepcrl_tools.bench.view import run

    b = run(map_name="tiny", scenario="P3-E1", max_steps=60, seed=2, repeats=1, seed_tries=1)
    assert b.sim_seconds > 0 and b.view_seconds > 0 and b.rrd_bytes > 0


@pytest.mark.slow
def test_bench_view_p8e5_under_ten_percent():
    from pepcrl_tools.bench.view import TARGET_RATIO, run

    b = run(map_name="grid3x3", scenario="P8-E5", max_steps=800, seed=1, algo="random")
    assert b.ratio < TARGET_RATIO, b


def test_rerun_cli_present():
    assert RERUN.exists() or shutil.which("rerun")
