"""The plots half of the view: attention W_g, rewards, Q-values and other series."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr

from analysis.rerun_arrow import tensors_array
from analysis.rerun_base import EpisodeInfo, LoggerBase
from analysis.rerun_style import _ACTIONS, packed, role_colors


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
                self._scalars(f"series/q/P{k}", q[:, k, :], _ACTIONS[: q.shape[2]])
        probs = getattr(ep, "action_probs", None)  # a baseline's actor (schema 1.2)
        if probs is not None:
            probs = np.asarray(probs, dtype=np.float64)
            self.stats.has_action_probs = True
            for k in range(n):
                self._scalars(f"series/pi/P{k}", probs[:, k, :], _ACTIONS[: probs.shape[2]])
        values = getattr(ep, "values", None)  # a baseline's critic (schema 1.2)
        if values is not None:
            self.stats.has_values = True
            self._scalars("series/value", np.asarray(values, dtype=np.float64), names, colors)
        captured = np.asarray(ep.evader_captured, dtype=bool).sum(axis=1)
        self._scalars("series/captured", captured[:, None], ["captured"])
        jams = (np.asarray(ep.bv) > self.congested).sum(axis=1)
        self._scalars("series/congested_lanes", jams[:, None], [f"lanes > {self.congested}"])
