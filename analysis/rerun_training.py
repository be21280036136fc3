"""Learner updates on the ``update`` timeline: PN scores, sampling, chosen, losses."""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any, Literal

import numpy as np
import rerun as rr

from analysis.rerun_arrow import vectors_array
from analysis.rerun_base import LoggerBase
from analysis.rerun_style import _CAPTURE_MARK, packed, role_colors


class TrainingParts(LoggerBase):
    """Logs ``training/``."""

    def _first_step(self) -> int:
        return int(self._step[0]) if len(self._step) else 0

    # -- learner updates
    def log_updates(
        self, updates: Iterable[Any], *, max_bars: int = 1000, max_charts: int = 400
    ) -> int:
        """Training views on the ``update`` timeline; returns how many records were shown.

        G can hold 10^5 experiences and a run thousands of updates, so the bar charts are
        bounded: at most ``max_charts`` updates per agent (evenly spaced, the last one
        always) and at most ``max_bars`` bars, each a bin of ``width`` consecutive
        experiences of G (mean PN score, summed sampling probability, chosen count).
        The scalars (beta, DQN loss, epsilon) keep every update.
        """
        start = time.perf_counter()
        by_agent: dict[int, list[Any]] = {}
        for u in updates:
            by_agent.setdefault(int(getattr(u, "agent", 0)), []).append(u)
        total = 0
        notes: list[str] = []
        for agent, records in sorted(by_agent.items()):
            records.sort(key=lambda u: int(getattr(u, "update", 0)))
            upd = np.array([int(getattr(u, "update", i)) for i, u in enumerate(records)])
            base = f"training/P{agent}"
            color = role_colors(agent + 1, "pursuer")[agent]
            pick = np.arange(len(records))
            if len(records) > max_charts:
                pick = np.unique(np.linspace(0, len(records) - 1, max_charts).round().astype(int))
            shown = [records[i] for i in pick]
            chart_index = [rr.TimeColumn("update", sequence=upd[pick])]
            scores = [np.asarray(getattr(u, "pn_scores", ()), np.float32) for u in shown]
            probs = [np.asarray(getattr(u, "sampling_probs", ()), np.float32) for u in shown]
            chosen = [np.asarray(getattr(u, "chosen_ids", ()), np.int64) for u in shown]
            g_max = max(
                [len(x) for x in scores + probs]
                + [int(c.max()) + 1 for c in chosen if len(c)]
                + [0]
            )
            width = max(1, -(-g_max // max_bars))
            bars = {
                "pn_scores": [_bin(x, width, "mean") for x in scores],
                "sampling_probs": [_bin(x, width, "sum") for x in probs],
                "chosen": [
                    np.bincount(c[c >= 0] // width, minlength=-(-max(len(x), 1) // width)).astype(
                        np.float32
                    )
                    for c, x in zip(chosen, scores, strict=True)
                ],
            }
            for name, rows in bars.items():
                if not any(len(r) for r in rows):
                    continue
                path = f"{base}/{name}"
                tint = _CAPTURE_MARK if name == "chosen" else color
                self.rec.send_columns(
                    path,
                    indexes=chart_index,
                    columns=rr.BarChart.columns(
                        values=vectors_array(rows), color=np.full(len(rows), packed(tint)[0])
                    ),
                )
                self.stats.rows[path] = len(rows)
                # The last of these updates also sits at the episode's first step, so the
                # charts are not empty on the default `step` timeline.
                last = len(rows) - 1
                self.rec.send_columns(
                    path,
                    indexes=[rr.TimeColumn("step", sequence=[self._first_step()])],
                    columns=rr.BarChart.columns(
                        values=vectors_array(rows[last:]), color=[packed(tint)[0]]
                    ),
                )
            index = [rr.TimeColumn("update", sequence=upd)]
            extra = sorted({k for u in records for k in getattr(u, "losses", {})})
            for name in ("beta", "dqn_loss", "epsilon", "actor_loss", "entropy", *extra):
                if name in extra:
                    vals = np.array([float(u.losses.get(name, np.nan)) for u in records])
                else:
                    vals = np.array([float(getattr(u, name, np.nan)) for u in records])
                if name in ("actor_loss", "entropy") and not np.any(vals):
                    continue  # the PEPCRL family and DQN have no actor
                if np.all(np.isnan(vals)):
                    continue
                path = f"{base}/{name}"
                self.rec.send_columns(path, indexes=index, columns=rr.Scalars.columns(scalars=vals))
                self.stats.rows[path] = len(vals)
            total += len(records)
            notes.append(
                f"* P{agent}: {len(records)} updates, bar charts for {len(shown)}; "
                f"|G| up to {g_max}, "
                + ("one bar per experience" if width == 1 else f"one bar per {width} experiences")
            )
        if notes:
            self._static(
                "training/about",
                rr.TextDocument(
                    "# Learner updates\n\nOn the `step` timeline the bars show the last "
                    "update logged with this episode; pick the `update` timeline (time "
                    "panel, bottom left) to scrub through them all and to see the losses. "
                    "Bars: mean PN score, summed sampling probability and times chosen, over "
                    "the experiences of G in order.\n\n" + "\n".join(notes),
                    media_type="text/markdown",
                ),
            )
        self.stats.has_training = total > 0
        self.stats.seconds += time.perf_counter() - start
        return total


def _bin(values: np.ndarray, width: int, how: Literal["mean", "sum"]) -> np.ndarray:
    """Consecutive bins of ``width`` values: their mean or sum (the last bin may be short)."""
    x = np.asarray(values, dtype=np.float32)
    if width <= 1 or len(x) == 0:
        return x
    bins = -(-len(x) // width)
    padded = np.zeros(bins * width, dtype=np.float64)
    padded[: len(x)] = x
    sums = padded.reshape(bins, width).sum(axis=1)
    if how == "sum":
        return sums.astype(np.float32)
    counts = np.full(bins, width, dtype=np.float64)
    counts[-1] = len(x) - width * (bins - 1)
    return (sums / counts).astype(np.float32)
