"""The view's layout (blueprint), known before any data is logged."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun.blueprint as rrb

from analysis.rerun_base import ViewStats
from analysis.rerun_style import Detail


def reward_range(reward_TN: np.ndarray | None, bonus: float = 100.0) -> tuple[float, float] | None:
    """The reward plot's y range without the capture spikes (V = 400 in eq. 14).

    A capture sets the axis to 400 and squeezes the per-step shaping (a few units) flat,
    so the range covers the rewards below ``bonus`` in size, padded; None when there is
    no spike to cut off.
    """
    if reward_TN is None:
        return None
    r = np.asarray(reward_TN, dtype=np.float64)
    r = r[np.isfinite(r)]
    if r.size == 0 or np.abs(r).max() < bonus:
        return None
    body = r[np.abs(r) < bonus]
    if body.size == 0:
        return None
    lo, hi = float(body.min()), float(body.max())
    pad = 0.1 * max(hi - lo, 1.0)
    return (lo - pad, hi + pad)


def make_blueprint(
    n_pursuers: int,
    stats: ViewStats,
    *,
    training_agents: Sequence[int] = (),
    reward_axis: tuple[float, float] | None = None,
    n_evaders: int | None = None,
) -> rrb.Blueprint:
    """Map on the left; series, attention and the event log on the right; the training
    views (when the file has learner updates) on a second top-level tab, full size."""
    scene = rrb.Spatial2DView(
        name="map",
        origin="/",
        contents=["+ /map/**", "+ /vehicles/**", "+ /targets/**", "+ /events/captures"],
        background=[24, 24, 28],
    )
    reward_name = "reward" if reward_axis is None else "reward (capture +400 off scale)"
    series = rrb.Tabs(
        rrb.TimeSeriesView(
            name=reward_name,
            origin="/series/reward",
            axis_y=rrb.ScalarAxis(range=reward_axis) if reward_axis is not None else None,
        ),
        rrb.TimeSeriesView(name="return", origin="/series/return"),
        rrb.TimeSeriesView(name="distance to target", origin="/series/distance"),
        *(
            [
                rrb.TimeSeriesView(name=f"Q-values of P{k}", origin=f"/series/q/P{k}")
                for k in range(n_pursuers)
            ]
            if stats.has_q_values
            else []
        ),
        *(
            [
                rrb.TimeSeriesView(name=f"π of P{k}", origin=f"/series/pi/P{k}")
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
        over = f"E0..E{n_evaders - 1}" if n_evaders else "the evaders"
        attention: rrb.Container | rrb.View = rrb.Tabs(
            rrb.Spatial2DView(
                name="W_g (rows: pursuers, columns: evaders)",
                origin="/attention/grid",
                background=[24, 24, 28],
            ),
            rrb.Grid(
                *[
                    rrb.BarChartView(
                        name=f"W_g row of P{k}: raw ψ scores over {over} (target: the highest)",
                        origin=f"/attention/P{k}",
                    )
                    for k in range(n_pursuers)
                ],
                name="per pursuer",
            ),
            rrb.TensorView(name="W_g tensor", origin="/attention/W_g"),
            name="attention",
        )
    else:
        attention = rrb.TextDocumentView(name="attention", origin="/attention/none")
    log_tabs = rrb.Tabs(
        rrb.TextLogView(name="events", origin="/events/log"),
        rrb.TextDocumentView(name="episode", origin="/episode/info"),
        name="log",
    )
    episode = rrb.Horizontal(
        scene,
        rrb.Vertical(series, attention, log_tabs, row_shares=[3.0, 2.5, 1.5]),
        column_shares=[3, 2],
        name="episode",
    )
    root: rrb.Container = episode
    if training_agents:
        training = rrb.Tabs(
            *[
                rrb.Horizontal(
                    rrb.Vertical(
                        rrb.BarChartView(
                            name=f"P{a}: PN score per experience of G",
                            origin=f"/training/P{a}/pn_scores",
                        ),
                        rrb.BarChartView(
                            name=f"P{a}: sampling probability",
                            origin=f"/training/P{a}/sampling_probs",
                        ),
                        rrb.BarChartView(
                            name=f"P{a}: times chosen", origin=f"/training/P{a}/chosen"
                        ),
                    ),
                    rrb.Vertical(
                        rrb.TimeSeriesView(
                            name=f"P{a}: losses and schedules per update (timeline 'update')",
                            origin=f"/training/P{a}",
                            contents=[
                                f"+ /training/P{a}/**",
                                f"- /training/P{a}/pn_scores",
                                f"- /training/P{a}/sampling_probs",
                                f"- /training/P{a}/chosen",
                            ],
                        ),
                        rrb.TextDocumentView(name="about", origin="/training/about"),
                        row_shares=[3, 1],
                    ),
                    column_shares=[3, 2],
                    name=f"training P{a}",
                )
                for a in training_agents
            ],
            name="training",
        )
        root = rrb.Tabs(episode, training, name="views")
    return rrb.Blueprint(
        root,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        # open paused on the first frame of the step timeline (a served or streamed
        # recording otherwise follows the data to its last frame)
        rrb.TimePanel(state="collapsed", timeline="step", play_state="paused"),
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
        n,
        plan_stats(ep, updates, detail=detail),
        training_agents=_agents_of(updates),
        reward_axis=reward_range(getattr(ep, "pursuer_reward", None)),
        n_evaders=int(np.shape(ep.evader_xy)[1]),
    )
