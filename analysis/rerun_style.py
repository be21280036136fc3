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

_PURSUER_COLORS = np.array(
    [
        [31, 119, 180],
        [23, 190, 207],
        [44, 160, 44],
        [148, 103, 189],
        [0, 90, 255],
        [120, 200, 255],
        [90, 210, 140],
        [180, 140, 240],
    ],
    dtype=np.uint8,
)
_EVADER_COLORS = np.array(
    [[214, 39, 40], [255, 127, 14], [227, 119, 194], [188, 60, 30], [250, 80, 120]],
    dtype=np.uint8,
)
_CAPTURED = np.array([110, 110, 110], dtype=np.uint8)
_BACKGROUND = np.array([150, 150, 150], dtype=np.uint8)
_ROAD = np.array([70, 70, 78], dtype=np.uint8)
_CAPTURE_MARK = np.array([255, 215, 0], dtype=np.uint8)
_ACTIONS = ("left", "straight", "right")

# Radii below zero are screen points, so the view reads at any zoom.
_R_ROAD, _R_LOAD, _R_JAM = -2.5, -1.2, -3.5
_R_PURSUER, _R_EVADER, _R_BACKGROUND, _R_CAPTURE = -6.0, -6.0, -2.0, -10.0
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
    "pursuers": 7.0,
}


def role_colors(count: int, role: Literal["pursuer", "evader"]) -> np.ndarray:
    """uint8 (count, 3): one colour per agent, cool hues for pursuers, warm for evaders."""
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
    """Per-lane colour and radius from background counts: green -> amber, congested red."""
    level = np.clip(np.asarray(bv_TL, dtype=np.int64), 0, threshold + 1)
    ramp = np.linspace(0.0, 1.0, threshold + 1)[:, None]
    low, high = np.array([60.0, 160.0, 90.0]), np.array([240.0, 170.0, 40.0])
    lut = np.vstack([low + (high - low) * ramp, [[235.0, 30.0, 30.0]]]).astype(np.uint8)
    radius = np.where(level > threshold, _R_JAM, _R_LOAD).astype(np.float32)
    return lut[level], radius
