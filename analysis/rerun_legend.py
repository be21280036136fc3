"""The key under the map: the lane-load ramp, the agents' marks and a target line."""

from __future__ import annotations

import numpy as np
import rerun as rr

from analysis.rerun_base import LoggerBase
from analysis.rerun_style import (
    _CAPTURE_MARK,
    _DRAW,
    _LABEL,
    _R_CAPTURE,
    _R_EVADER,
    _R_HOLE,
    _R_JAM,
    _R_LABEL,
    _R_LOAD,
    _R_PURSUER,
    _R_TARGET,
    _VIEW_BACKGROUND,
    load_ramp,
    role_colors,
)
from pepcrl_tools.sim.network import RoadNetwork


class LegendParts(LoggerBase):
    """Logs ``map/legend/``."""

    def _log_legend(self, net: RoadNetwork) -> None:
        """A key below the map: the lane-load ramp, the agents' marks, a target line."""
        pts = np.concatenate([np.asarray(ln.shape, dtype=np.float64) for ln in net.lanes])
        (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
        w, h = max(x1 - x0, 1.0), max(y1 - y0, 1.0)
        self._map_extent = float(max(w, h))
        y = y1 + 0.08 * h  # outside the map (+y is down on screen in a 2D view)
        ramp = load_ramp(self.congested)
        levels = len(ramp)
        seg = 0.45 * w / levels
        xs = x0 + seg * np.arange(levels + 1)
        strips = np.stack(
            [np.stack([xs[:-1], np.full(levels, y)], 1), np.stack([xs[1:], np.full(levels, y)], 1)],
            axis=1,
        ).astype(np.float32)
        radii = np.full(levels, _R_LOAD * 2.5, np.float32)
        radii[-1] = _R_JAM * 1.4
        self._static(
            "map/legend/load",
            rr.LineStrips2D(strips, colors=ramp, radii=radii, draw_order=_DRAW["legend"]),
        )
        row = 0.1 * h  # a label sits centred under its mark: rows leave room for it
        xb = x0 + 0.8 * w
        p_col, e_col = role_colors(1, "pursuer")[0], role_colors(1, "evader")[0]
        marks = np.array([[xb, y], [xb, y + row], [xb, y + 3 * row]], np.float32)
        self._static(
            "map/legend/marks",
            rr.Points2D(
                marks,
                colors=np.array([p_col, e_col, _CAPTURE_MARK]),
                radii=[_R_PURSUER, _R_EVADER, _R_CAPTURE],
                draw_order=_DRAW["legend"],
            ),
        )
        self._static(
            "map/legend/marks_inner",
            rr.Points2D(
                marks[1:2],
                colors=np.array(_VIEW_BACKGROUND, np.uint8),
                radii=_R_HOLE,
                draw_order=_DRAW["legend"] + 0.1,
            ),
        )
        self._static(
            "map/legend/target",
            rr.LineStrips2D(
                [[[xb - 0.06 * w, y + 2 * row], [xb + 0.06 * w, y + 2 * row]]],
                colors=p_col,
                radii=_R_TARGET * 1.5,
                draw_order=_DRAW["legend"],
            ),
        )
        ramp_mid = x0 + 0.225 * w
        self._static(
            "map/legend/text",
            rr.Points2D(
                np.array(
                    [[ramp_mid, y], [ramp_mid, y + row]]
                    + [[xb, y + (k + 0.3) * row] for k in range(4)],
                    np.float32,
                ),
                colors=_LABEL,
                radii=_R_LABEL,
                labels=[
                    f"lane load: 0 -> {self.congested} vehicles",
                    f"red: more than {self.congested}",
                    "pursuer",
                    "evader (grey: caught)",
                    "target line",
                    "capture",
                ],
                show_labels=True,
                draw_order=_DRAW["legend"],
            ),
        )
