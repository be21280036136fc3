"""The plots half of the view: attention W_g, rewards, Q-values and other series."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr

from analysis.rerun_arrow import strips_array, tensors_array
from analysis.rerun_base import EpisodeInfo, LoggerBase
from analysis.rerun_style import (
    _ACTION_COLORS,
    _ACTIONS,
    _LABEL,
    _R_LABEL,
    heat_colors,
    packed,
    role_colors,
)


class SeriesParts(LoggerBase):
    """Logs ``attention/`` and ``series/``."""

    def _log_attention(self, ep: Any, info: EpisodeInfo) -> None:
        attention = getattr(ep, "attention", None)
        if attention is None:
            self._static(
                "attention/none",
                rr.TextDocument(
                    f"The policy of this episode (**{info.algo}**) has no group attention "
                    "W_g, so there is nothing to show here. Episodes of `pepcrl` and "
                    "`a-mvp` log W_g at every step.",
                    media_type="text/markdown",
                ),
            )
            return
        w = np.asarray(attention, dtype=np.float32)  # (T1, N, M)
        t1, n, m = w.shape
        self.stats.has_attention = True
        self._columns(
            "attention/W_g",
            rr.Tensor.columns(data=tensors_array(w, ["pursuer", "evader"])),
        )
        colors = role_colors(n, "pursuer")
        for k in range(n):
            path = f"attention/P{k}"
            # (BarChart.from_fields cannot hold a colour without values, so it rides along)
            self._columns(
                path,
                rr.BarChart.columns(
                    values=tensors_array(w[:, k]), color=np.full(t1, packed(colors[k])[0])
                ),
            )
        self._log_attention_grid(w)

    def _log_attention_grid(self, w: np.ndarray) -> None:
        """W_g as a labelled heat map: a cell per (pursuer, evader) with its value
        written in it, the rows and columns named, and a colour scale under it.

        The colours span the episode's own range of W_g (ψ's raw scores, not
        probabilities), so they compare across steps.
        """
        t1, n, m = w.shape
        finite = w[np.isfinite(w)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        dx = 2.6  # a cell is 2.6 x 1 scene units: wide enough for its value
        cols, rows = np.meshgrid(np.arange(m) * dx, np.arange(n))
        centres = np.stack([cols.ravel(), rows.ravel()], axis=1).astype(np.float32)
        half = np.array([dx / 2 - 0.5, 0.0], np.float32)
        cells = np.stack([centres - half, centres + half], axis=1).reshape(-1, 2)
        self._static(
            "attention/grid/cells",
            rr.LineStrips2D(strips_array(cells, np.full(n * m, 2)), radii=0.45, draw_order=1.0),
        )
        self._columns(
            "attention/grid/cells",
            rr.LineStrips2D.columns(colors=packed(heat_colors(w.reshape(-1), lo, hi))).partition(
                np.full(t1, n * m)
            ),
        )
        self._static(
            "attention/grid/values",
            rr.Points2D(
                centres - [0.0, 0.25],
                colors=_LABEL,
                radii=_R_LABEL,
                show_labels=True,
                draw_order=2.0,
            ),
        )
        text = np.char.mod("%.2f", w.reshape(-1).astype(np.float64)).astype(object)
        self._columns(
            "attention/grid/values",
            rr.Points2D.columns(labels=text).partition(np.full(t1, n * m)),
        )
        axes = [(-1.8, i - 0.25, f"P{i}") for i in range(n)]
        axes += [(j * dx, -1.0, f"E{j}") for j in range(m)]
        ticks = np.linspace(lo, hi, min(m + 1, 4))
        bar_x = np.linspace(-0.8, (m - 1) * dx + 0.8, len(ticks))
        axes += [(float(x), n + 0.2, f"{v:.2f}") for x, v in zip(bar_x, ticks, strict=True)]
        self._static(
            "attention/grid/axes",
            rr.Points2D(
                np.array([(x, y) for x, y, _ in axes], np.float32),
                colors=_LABEL,
                radii=_R_LABEL,
                labels=[t for _, _, t in axes],
                show_labels=True,
                draw_order=2.0,
            ),
        )
        bar = np.linspace(lo, hi, 32)
        xs = np.linspace(-0.8, (m - 1) * dx + 0.8, len(bar) + 1)
        seg = (
            np.stack(
                [
                    np.stack([xs[:-1], np.full(len(bar), n - 0.3)], 1),
                    np.stack([xs[1:], np.full(len(bar), n - 0.3)], 1),
                ],
                axis=1,
            )
            .reshape(-1, 2)
            .astype(np.float32)
        )
        self._static(
            "attention/grid/scale",
            rr.LineStrips2D(
                strips_array(seg, np.full(len(bar), 2)),
                colors=heat_colors(bar, lo, hi),
                radii=0.15,
                draw_order=1.0,
            ),
        )

    def _scalars(
        self,
        path: str,
        values_TK: np.ndarray,
        names: Sequence[str],
        colors: np.ndarray | None = None,
    ) -> None:
        values = np.asarray(values_TK, dtype=np.float64)
        t1, k = values.shape
        self._static(
            path,
            rr.SeriesLines(names=list(names), colors=colors if colors is not None else None),
        )
        self._columns(
            path,
            rr.Scalars.columns(scalars=values.reshape(-1)).partition(np.full(t1, k)),
        )

    def _log_series(self, ep: Any) -> None:
        reward = np.asarray(ep.pursuer_reward, dtype=np.float64)
        t1, n = reward.shape
        names = [f"P{i}" for i in range(n)]
        colors = role_colors(n, "pursuer")
        self._scalars("series/reward", reward, names, colors)
        self._scalars("series/return", np.cumsum(reward, axis=0), names, colors)
        self._scalars("series/distance", np.asarray(ep.pursuer_distance), names, colors)
        q = getattr(ep, "q_values", None)
        if q is not None:
            q = np.asarray(q, dtype=np.float64)
            self.stats.has_q_values = True
            for k in range(n):
                names_k = [f"P{k} Q({a})" for a in _ACTIONS[: q.shape[2]]]
                self._scalars(f"series/q/P{k}", q[:, k, :], names_k, _ACTION_COLORS[: q.shape[2]])
        probs = getattr(ep, "action_probs", None)  # a baseline's actor (schema 1.2)
        if probs is not None:
            probs = np.asarray(probs, dtype=np.float64)
            self.stats.has_action_probs = True
            for k in range(n):
                self._scalars(
                    f"series/pi/P{k}",
                    probs[:, k, :],
                    [f"P{k} π({a})" for a in _ACTIONS[: probs.shape[2]]],
                    _ACTION_COLORS[: probs.shape[2]],
                )
        values = getattr(ep, "values", None)  # a baseline's critic (schema 1.2)
        if values is not None:
            self.stats.has_values = True
            self._scalars("series/value", np.asarray(values, dtype=np.float64), names, colors)
        captured = np.asarray(ep.evader_captured, dtype=bool).sum(axis=1)
        self._scalars("series/captured", captured[:, None], ["captured"])
        jams = (np.asarray(ep.bv) > self.congested).sum(axis=1)
        self._scalars("series/congested_lanes", jams[:, None], [f"lanes > {self.congested}"])
