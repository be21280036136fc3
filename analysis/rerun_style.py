"""Styling of the Rerun view: palettes, radii, draw order and the congestion ramp.

Every colour the view uses is chosen here, so the agents, the congestion ramp and the
series stay apart from each other (``tests/test_view_style.py`` measures it).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pyarrow as pa

APPLICATION_ID = "pepcrl-tools"
CONGESTED = 10
"""A lane holding more background vehicles than this is congested (paper §V case study)."""

Detail = Literal["full", "agents"]

# Pursuers: blues, cyans, greens and violets, each far from the others in CIELAB (a
# search over cool hues; tests/test_view_style.py checks the distances). Evaders:
# magentas, pink and white, far from every pursuer and from the congestion ramp (grey ->
# orange, red when congested), and drawn as rings rather than discs.
_PURSUER_COLORS = np.array(
    [
        [77, 195, 255],
        [85, 255, 0],
        [166, 77, 255],
        [140, 255, 159],
        [77, 255, 255],
        [119, 178, 0],
        [0, 128, 255],
        [152, 98, 178],
    ],
    dtype=np.uint8,
)
_EVADER_COLORS = np.array(
    [[255, 40, 210], [255, 255, 255], [255, 150, 200], [200, 0, 120], [255, 200, 255]],
    dtype=np.uint8,
)
_CAPTURED = np.array([110, 110, 110], dtype=np.uint8)
_BACKGROUND = np.array([150, 150, 150], dtype=np.uint8)
_ROAD = np.array([70, 70, 78], dtype=np.uint8)
_CAPTURE_MARK = np.array([255, 215, 0], dtype=np.uint8)
_LABEL = np.array([255, 255, 255], dtype=np.uint8)
_VIEW_BACKGROUND = (24, 24, 28)
_ACTIONS = ("left", "straight", "right")
_ACTION_COLORS = np.array([[70, 150, 255], [235, 235, 235], [255, 140, 0]], dtype=np.uint8)
"""left blue, straight white, right orange: one colour per turn in every Q and π plot."""
_LOAD_LOW, _LOAD_HIGH, _LOAD_JAM = (95, 95, 105), (250, 150, 30), (235, 30, 30)

# Radii below zero are screen points, so the view reads at any zoom.
_R_ROAD, _R_LOAD, _R_JAM = -2.5, -1.2, -3.5
_R_PURSUER, _R_EVADER, _R_BACKGROUND, _R_CAPTURE = -6.0, -7.0, -2.0, -11.0
_R_RIM, _R_HOLE, _R_LABEL = -8.0, -3.5, -0.5
_R_TRAIL, _R_TARGET = -1.5, -1.0
_DRAW = {
    "roads": 0.0,
    "congestion": 1.0,
    "jams": 1.5,
    "trails": 2.0,
    "targets": 3.0,
    "background": 4.0,
    "captures": 5.0,
    "evaders": 6.0,
    "holes": 6.5,
    "rims": 6.8,
    "pursuers": 7.0,
    "labels": 8.0,
    "legend": 9.0,
}


def role_colors(count: int, role: Literal["pursuer", "evader"]) -> np.ndarray:
    """uint8 (count, 3): one colour per agent: cool hues for pursuers, magentas for evaders."""
    palette = _PURSUER_COLORS if role == "pursuer" else _EVADER_COLORS
    return palette[np.arange(count) % len(palette)]


def packed(colors_K3: np.ndarray) -> np.ndarray:
    """uint32 (K,) 0xRRGGBBAA from uint8 (K, 3): what Rerun stores, with no per-call conversion."""
    c = np.asarray(colors_K3, dtype=np.uint32).reshape(-1, 3)
    return (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | np.uint32(0xFF)


def texts(table: np.ndarray, index: np.ndarray) -> pa.Array:
    """A Utf8 column: ``table[index]`` for an object array of strings, built in C."""
    return pa.array(np.asarray(table, dtype=object)[index], type=pa.utf8())


def load_colors(bv_TL: np.ndarray, threshold: int = CONGESTED) -> tuple[np.ndarray, np.ndarray]:
    """Per-lane colour and radius from background counts: grey -> orange, congested red."""
    level = np.clip(np.asarray(bv_TL, dtype=np.int64), 0, threshold + 1)
    lut = load_ramp(threshold)
    radius = np.where(level > threshold, _R_JAM, _R_LOAD).astype(np.float32)
    return lut[level], radius


def load_ramp(threshold: int = CONGESTED) -> np.ndarray:
    """uint8 (threshold + 2, 3): the lane colour for 0..threshold vehicles, then congested."""
    ramp = np.linspace(0.0, 1.0, threshold + 1)[:, None]
    low, high = np.array(_LOAD_LOW, float), np.array(_LOAD_HIGH, float)
    return np.vstack([low + (high - low) * ramp, [_LOAD_JAM]]).round().astype(np.uint8)


def lab(colors_K3: np.ndarray) -> np.ndarray:
    """CIELAB (D65) of sRGB uint8 colours, (K, 3): distances here match what eyes see."""
    c = np.asarray(colors_K3, dtype=np.float64).reshape(-1, 3) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = (
        lin
        @ np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]).T
    )
    xyz /= np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack(
        [116 * f[:, 1] - 16, 500 * (f[:, 0] - f[:, 1]), 200 * (f[:, 1] - f[:, 2])], axis=1
    )


def min_distance(a_K3: np.ndarray, b_J3: np.ndarray | None = None) -> float:
    """Smallest CIELAB distance (ΔE76) within ``a`` (pairs), or between ``a`` and ``b``."""
    la = lab(a_K3)
    lb = la if b_J3 is None else lab(b_J3)
    d = np.linalg.norm(la[:, None] - lb[None], axis=2)
    if b_J3 is None:
        d[np.eye(len(la), dtype=bool)] = np.inf
    return float(d.min())


def heat_colors(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """uint8 (..., 3): a dark-blue -> teal -> yellow ramp over [lo, hi] (NaN: grey)."""
    stops = np.array([[30, 30, 110], [30, 140, 150], [120, 200, 90], [250, 230, 60]], float)
    v = np.asarray(values, dtype=np.float64)
    t = np.clip((v - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0) * (len(stops) - 1)
    i = np.minimum(np.floor(np.nan_to_num(t)).astype(np.int64), len(stops) - 2)
    frac = (np.nan_to_num(t) - i)[..., None]
    out = stops[i] * (1 - frac) + stops[i + 1] * frac
    out[np.isnan(v)] = 90.0
    return out.round().astype(np.uint8)
