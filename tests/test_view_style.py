"""The Rerun view's colours stay apart (issue 15, item 13): measured in CIELAB (ΔE76)."""

from __future__ import annotations

import numpy as np

from analysis.rerun_style import (
    _ACTION_COLORS,
    _ROAD,
    _VIEW_BACKGROUND,
    heat_colors,
    lab,
    load_ramp,
    min_distance,
    role_colors,
)


def test_lab_of_known_colours() -> None:
    np.testing.assert_allclose(lab(np.array([255, 255, 255])), [[100.0, 0.0, 0.0]], atol=0.05)
    np.testing.assert_allclose(lab(np.array([0, 0, 0])), [[0.0, 0.0, 0.0]], atol=0.05)
    # sRGB red is L 53.24, a 80.09, b 67.20
    np.testing.assert_allclose(lab(np.array([255, 0, 0])), [[53.24, 80.09, 67.20]], atol=0.1)


def test_pursuers_are_told_apart() -> None:
    # the old palette's closest pair (P0/P4, two blues) was 28; six pursuers now keep 35
    assert min_distance(role_colors(6, "pursuer")) > 35
    assert min_distance(role_colors(8, "pursuer")) > 35


def test_evaders_stand_out_from_pursuers_and_the_congestion_ramp() -> None:
    evaders = role_colors(5, "evader")
    assert min_distance(evaders) > 20
    assert min_distance(role_colors(8, "pursuer"), evaders) > 30
    # the old warm evaders came within 12.5 of the green -> amber -> red ramp
    assert min_distance(evaders, load_ramp()) > 30
    assert min_distance(role_colors(8, "pursuer"), load_ramp()) > 30


def test_agents_and_turns_stand_out_from_the_dark_map() -> None:
    dark = np.array([_VIEW_BACKGROUND, _ROAD])
    assert min_distance(role_colors(8, "pursuer"), dark) > 40
    assert min_distance(role_colors(5, "evader"), dark) > 40
    assert min_distance(_ACTION_COLORS) > 40  # Q/π: left, straight, right


def test_congestion_ramp_is_monotone_and_ends_in_red() -> None:
    ramp = load_ramp(10)
    assert ramp.shape == (12, 3)
    lightness = lab(ramp[:-1])[:, 0]
    assert np.all(np.diff(lightness) > 0)  # more vehicles, brighter lane
    assert tuple(ramp[-1]) == (235, 30, 30)


def test_heat_colors_ends_and_nan() -> None:
    c = heat_colors(np.array([0.0, 1.0, np.nan]), 0.0, 1.0)
    assert tuple(c[0]) == (30, 30, 110) and tuple(c[1]) == (250, 230, 60)
    assert tuple(c[2]) == (90, 90, 90)
    assert np.all(np.diff(lab(heat_colors(np.linspace(0, 1, 9), 0, 1))[:, 0]) > 0)
