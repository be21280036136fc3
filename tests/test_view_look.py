"""What the Rerun view shows a reader (issue 15, item 13), checked in the saved .rrd."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_view import rrd_column, rrd_entities

import maps
from analysis.rerun_blueprint import reward_range
from analysis.rerun_view import EpisodeInfo, episode_to_rerun
from pepcrl_tools.sim.network import RoadNetwork
from pepcrl_tools.testing.rerun_episode import synthetic_episode


@pytest.fixture(scope="module")
def net() -> RoadNetwork:
    path, _, _ = maps.resolve("tiny")
    return RoadNetwork.from_bytes(Path(path).read_bytes())


def test_overlapping_agents_share_one_white_label(net: RoadNetwork, tmp_path: Path) -> None:
    ep, ref = synthetic_episode(net, n_pursuers=3, n_evaders=1, steps=30)
    ep.pursuer_xy[4] = ep.pursuer_xy[4, 0]  # all three pursuers on one spot at frame 4
    ep.evader_xy[4] = ep.pursuer_xy[4, 0] + 1000.0  # the evader far away
    out = tmp_path / "labels.rrd"
    episode_to_rerun(net, ep, EpisodeInfo.from_ref(ref), path=out)
    labels = rrd_column(out, "/vehicles/labels", "Points2D:labels")
    assert labels[4] == ["P0 P1 P2", "E0"]
    ents = rrd_entities(out)
    # discs with rims for pursuers, rings (a dark hole) for evaders
    assert ents["/vehicles/pursuer_rims"]["rows"] == 31
    assert ents["/vehicles/evader_holes"]["rows"] == 31
    for path in ("/map/legend/load", "/map/legend/marks", "/map/legend/text"):
        assert ents[path]["static_rows"] >= 1, path


def test_caught_evader_label_says_when(net: RoadNetwork, tmp_path: Path) -> None:
    ep, ref = synthetic_episode(net, n_pursuers=2, n_evaders=1, steps=30)
    caught = np.flatnonzero(ep.evader_captured[:, 0])
    out = tmp_path / "caught.rrd"
    episode_to_rerun(net, ep, EpisodeInfo.from_ref(ref), path=out)
    labels = rrd_column(out, "/vehicles/labels", "Points2D:labels")
    text = " ".join(labels[-1])
    if caught.size:
        assert f"E0 caught @{int(ep.step[caught[0]])}" in text
        assert "caught" not in " ".join(labels[0])
    else:
        assert "caught" not in text


def test_attention_grid_writes_every_value(net: RoadNetwork, tmp_path: Path) -> None:
    ep, ref = synthetic_episode(net, n_pursuers=3, n_evaders=2, steps=20, with_policy_outputs=True)
    out = tmp_path / "grid.rrd"
    episode_to_rerun(net, ep, EpisodeInfo.from_ref(ref), path=out)
    values = rrd_column(out, "/attention/grid/values", "Points2D:labels")
    assert values[6] == [f"{v:.2f}" for v in ep.attention[6].ravel().astype(np.float64)]
    cells = rrd_column(out, "/attention/grid/cells", "LineStrips2D:colors")
    assert len(cells[6]) == 6
    # the highest value of the episode gets the ramp's top colour (yellow), packed RGBA
    t, k = np.unravel_index(np.argmax(ep.attention.reshape(len(ep.attention), -1)), (21, 6))
    assert cells[t][k] == (250 << 24) | (230 << 16) | (60 << 8) | 0xFF


def test_reward_axis_leaves_out_capture_spikes() -> None:
    r = np.array([[1.0, -2.0], [400.0, 3.0], [0.5, 2.0]])
    lo, hi = reward_range(r)
    assert lo == pytest.approx(-2.5) and hi == pytest.approx(3.5)
    assert reward_range(np.array([[1.0, 2.0]])) is None  # no spike: the viewer's own range
