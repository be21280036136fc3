"""The view's layout (blueprint), known before any data is logged."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun.blueprint as rrb

from analysis.rerun_base import ViewStats
from analysis.rerun_style import Detail


def make_blueprint(
    n_pursuers: int, stats: ViewStats, *, training_agents: Sequence[int] = ()
) -> rrb.Blueprint:
    """Map on the left; series, attention and the event log on the right."""
    scene = rrb.Spatial2DView(
        name="map",
        origin="/",
        contents=["+ /map/**", "+ /vehicles/**", "+ /targets/**", "+ /events/captures"],
        background=[24, 24, 28],
    )
    series = rrb.Tabs(
        rrb.TimeSeriesView(name="reward", origin="/series/reward"),
        rrb.TimeSeriesView(name="return", origin="/series/return"),
        rrb.TimeSeriesView(name="distance to target", origin="/series/distance"),
        *(
            [
                rrb.TimeSeriesView(name=f"Q P{k}", origin=f"/series/q/P{k}")
                for k in range(n_pursuers)
            ]
            if stats.has_q_values
            else []
        ),
        *(
            [
                rrb.TimeSeriesView(name=f"π P{k}", origin=f"/series/pi/P{k}")
                for k in range(n_pursuers)
            ]
            if stats.has_action_probs
            else []
        ),
        *([rrb.TimeSeriesView(name="value", origin="/series/value")] if stats.has_values else []),
        rrb.TimeSeriesView(
            name="captures & congestion",
            contents=["+ /series/captured", "+ /series/congested_lanes"],
        ),
        name="series",
    )
    if stats.has_attention:
        attention: rrb.Container | rrb.View = rrb.Tabs(
            rrb.TensorView(name="W_g", origin="/attention/W_g"),
            rrb.Grid(
                *[
                    rrb.BarChartView(name=f"W_g P{k}", origin=f"/attention/P{k}")
                    for k in range(n_pursuers)
                ],
                name="per pursuer",
            ),
            name="attention",
        )
    else:
        attention = rrb.TextDocumentView(name="attention", origin="/attention/none")
    right: list[rrb.Container | rrb.View] = [series, attention]
    if training_agents:
        right.append(
            rrb.Tabs(
                *[
                    rrb.Vertical(
                        rrb.BarChartView(name="PN scores", origin=f"/training/P{a}/pn_scores"),
                        rrb.BarChartView(
                            name="sampling prob.", origin=f"/training/P{a}/sampling_probs"
                        ),
                        rrb.BarChartView(name="chosen", origin=f"/training/P{a}/chosen"),
                        name=f"training P{a}",
                    )
                    for a in training_agents
                ],
                rrb.TextDocumentView(name="about", origin="/training/about"),
                name="training",
            )
        )
    right.append(
        rrb.Tabs(
            rrb.TextLogView(name="events", origin="/events/log"),
            rrb.TextDocumentView(name="episode", origin="/episode/info"),
            name="log",
        )
    )
    shares = [3.0, 2.5, 1.5, 1.5][: len(right)]
    if training_agents:
        shares = [3.0, 2.0, 2.0, 1.2]
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.Vertical(*right, row_shares=shares), column_shares=[3, 2]),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )


def _agents_of(updates: Sequence[Any]) -> list[int]:
    return sorted({int(getattr(u, "agent", 0)) for u in updates})


def plan_stats(ep: Any, updates: Sequence[Any] = (), *, detail: Detail = "full") -> ViewStats:
    """What the recording will hold, known before logging so the blueprint can go first."""
    return ViewStats(
        has_attention=getattr(ep, "attention", None) is not None,
        has_q_values=getattr(ep, "q_values", None) is not None,
        has_action_probs=getattr(ep, "action_probs", None) is not None,
        has_values=getattr(ep, "values", None) is not None,
        has_background=detail == "full" and getattr(ep, "background_xy", None) is not None,
        has_training=bool(updates),
    )


def episode_blueprint(
    ep: Any, updates: Sequence[Any] = (), *, detail: Detail = "full"
) -> rrb.Blueprint:
    n = int(np.shape(ep.pursuer_xy)[1])
    return make_blueprint(
        n, plan_stats(ep, updates, detail=detail), training_agents=_agents_of(updates)
    )
