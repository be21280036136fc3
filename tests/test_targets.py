"""Target rules: nearest, and the team 'cover' assignment (sim/targets, agents.networks)."""

from __future__ import annotations

import numpy as np
import pytest

from pepcrl_tools.agents.config import CognitionConfig
from pepcrl_tools.agents.networks import select_targets
from pepcrl_tools.offline.logs import last_frame_targets, target_rule
from pepcrl_tools.sim.config import ConfigError
from pepcrl_tools.sim.targets import cover_targets

INF = np.inf


def test_cover_gives_every_live_evader_a_pursuer_cheapest_pair_first():
    cost = np.array([[1.0, 2.0, 9.0], [1.5, 8.0, 9.0], [2.0, 3.0, 9.0], [4.0, 5.0, 6.0]])
    # by hand: (0, 0) costs 1; then among pursuers 1-3 and evaders 1-2, (2, 1) costs 3;
    # then (3, 2) costs 6; pursuer 1, left over, takes its cheapest evader, 0
    assert cover_targets(cost).tolist() == [0, 0, 1, 2]
    # each row's own minimum sends every pursuer after evader 0
    assert cost.argmin(axis=1).tolist() == [0, 0, 0, 0]


def test_cover_skips_dead_columns_breaks_ties_row_major_and_handles_no_live_evader():
    cost = np.array([[INF, 3.0, 3.0], [INF, 3.0, 1.0], [INF, 2.0, 5.0]])
    assert cover_targets(cost).tolist() == [1, 2, 1]
    assert cover_targets(np.array([[INF, 1.0], [INF, 1.0]])).tolist() == [1, 1]
    assert cover_targets(np.array([[1.0, 1.0], [1.0, 1.0]])).tolist() == [0, 1]
    assert cover_targets(np.full((3, 2), INF)).tolist() == [-1, -1, -1]
    # fewer pursuers than evaders: each still gets one, none twice while some are uncovered
    assert cover_targets(np.array([[5.0, 1.0, 2.0]])).tolist() == [1]


def test_select_targets_cover_reads_the_cost_minus_w_g_and_masks_captured():
    w = -np.array([[1.0, 2.0, 9.0], [1.5, 8.0, 9.0], [2.0, 3.0, 9.0], [4.0, 5.0, 6.0]])
    free = np.zeros(3, dtype=bool)
    assert select_targets(w.astype(np.float32), free, "cover").tolist() == [0, 0, 1, 2]
    assert select_targets(w.astype(np.float32), free, "argmax").tolist() == [0, 0, 0, 0]
    cap = np.array([True, False, False])
    assert select_targets(w.astype(np.float32), cap, "cover").tolist() == [1, 1, 1, 2]
    assert select_targets(w.astype(np.float32), np.ones(3, bool), "cover").tolist() == [-1] * 4


def test_offline_last_frame_targets_follow_the_runs_rule():
    class D:
        pass

    d = D()
    d.evader_captured = np.zeros((1, 3), dtype=bool)
    d.pursuer_lane = np.zeros((1, 4), np.int32)
    d.attention = -np.array([[[1.0, 2.0, 9.0], [1.5, 8.0, 9.0], [2.0, 3.0, 9.0], [4.0, 5.0, 6.0]]])
    assert last_frame_targets(d, 0).tolist() == [0, 0, 0, 0]
    assert last_frame_targets(d, 0, "cover").tolist() == [0, 0, 1, 2]
    cover = {"train_config": {"algo": "pepcrl"}, "cognition_config": {"target_rule": "cover"}}
    assert target_rule(cover) == "cover"
    # runs from before the field read their targets by argmax; b-mvp's one-hot always is
    assert target_rule({"train_config": {"algo": "pepcrl"}, "cognition_config": {}}) == "argmax"
    assert target_rule({**cover, "train_config": {"algo": "b-mvp"}}) == "argmax"


def test_target_rule_config_default_legacy_and_bad_value():
    assert CognitionConfig().target_rule == "cover"
    assert CognitionConfig.from_dict({}).target_rule == "argmax"
    with pytest.raises(ConfigError, match="target_rule"):
        CognitionConfig(target_rule="nearest")  # type: ignore[arg-type]
