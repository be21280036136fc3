"""Recording the real world (libsumo, tiny map): same seed twice gives the same bytes,
and the log holds exactly the frames the world produced."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("libsumo")

from test_recorders import assert_frames_equal  # noqa: E402

import maps  # noqa: E402
from pepcrl_tools.agents.heuristics import make_heuristic  # noqa: E402
from pepcrl_tools.runner import run_episode  # noqa: E402
from pepcrl_tools.sim.config import Scenario, SimConfig  # noqa: E402
from pepcrl_tools.sim.network import RoadNetwork  # noqa: E402
from pepcrl_tools.sim.world import PursuitWorld  # noqa: E402
from recorders import RunWriter, map_sha256, open_run, steps_frame  # noqa: E402


class _Tee:
    """Writes to the episode and keeps what it was given."""

    def __init__(self, ep) -> None:
        self.ep = ep
        self.frames: list = []

    def write_step(self, frame, q_values=None, attention=None, feature=None) -> None:
        self.frames.append(frame)
        self.ep.write_step(frame, q_values, attention, feature)


def _record(world, net, sc, config, net_xml: bytes, out: Path, seeds: list[int]) -> list:
    kept = []
    manifest = {"run_id": "tiny-run", "seed": 5, "sim_config": config.to_dict()}
    with RunWriter(out, manifest=manifest, net_xml=net_xml, wall_times=False) as w:
        for k, s in enumerate(seeds):
            policy = make_heuristic("greedy", net, sc, s)
            ep = w.begin_episode(
                {
                    "run_id": "tiny-run",
                    "episode_id": k,
                    "seed": s,
                    "map_name": "tiny",
                    "map_sha256": map_sha256(net_xml),
                    "scenario": sc,
                    "algo": "greedy",
                    "kind": "eval",
                    "sim_config": config,
                }
            )
            tee = _Tee(ep)
            summary = run_episode(world, policy, s, sink=tee)
            ep.end(summary)
            kept.append((tee.frames, summary))
    return kept


def test_world_recording_is_deterministic_and_exact(tmp_path: Path) -> None:
    net_file, n_bg, _name = maps.resolve("tiny")
    net_xml = Path(net_file).read_bytes()
    net = RoadNetwork.from_bytes(net_xml, name=net_file)
    sc = Scenario.parse("P3-E1")
    config = SimConfig(max_steps=40)
    with PursuitWorld(net, sc, config, n_background=n_bg) as world:
        first = _record(world, net, sc, config, net_xml, tmp_path / "a", [11, 12])
        _record(world, net, sc, config, net_xml, tmp_path / "b", [11, 12])
    a, b = tmp_path / "a" / "part-00000.mcap", tmp_path / "b" / "part-00000.mcap"
    assert a.read_bytes() == b.read_bytes()
    run = open_run(tmp_path / "a")
    assert run.problems == [] and run.network_xml() == net_xml
    assert RoadNetwork.from_bytes(run.network_xml()).n_lanes == net.n_lanes
    for ref, (frames, summary) in zip(run.episodes, first, strict=True):
        assert ref.steps == summary.steps and ref.frames == len(frames)
        assert ref.captures == tuple(summary.captures)
        assert np.array_equal(ref.reward_per_agent, summary.reward_per_agent)
        data = run.load_episode(ref)
        for i, f in enumerate(frames):
            assert_frames_equal(f, data.frame(i))
    rows = steps_frame(tmp_path / "a").collect()
    assert rows.height == sum(len(f) for f, _ in first) * 3
