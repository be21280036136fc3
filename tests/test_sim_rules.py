"""Capture rules and the eq. 14 reward, against hand-computed cases (no SUMO)."""

from __future__ import annotations

import numpy as np
import pytest

from pepcrl_tools.sim.capture import body_distance_swept, capture_matrix, segment_distance
from pepcrl_tools.sim.reward import pursuit_rewards

L = 5.0


def _cap(rule, p0, pa0, p1, pa1, e0, ea0, e1, ea1):
    return capture_matrix(
        rule,
        d_min=5.0,
        length=L,
        p_prev=np.array([p0], float),
        p_ang_prev=np.array([pa0], float),
        p_now=np.array([p1], float),
        p_ang_now=np.array([pa1], float),
        e_prev=np.array([e0], float),
        e_ang_prev=np.array([ea0], float),
        e_now=np.array([e1], float),
        e_ang_now=np.array([ea1], float),
    )[0, 0]


def test_rear_approach_point_rule_never_captures_swept_does():
    # follower front at y=0, leader front at y=7.5 (SUMO's length + minGap), both heading north
    args = ((0, 0), 0, (0, 0), 0, (0, 7.5), 0, (0, 7.5), 0)
    assert not _cap("point", *args)  # front-bumper distance 7.5 m > 5 m
    assert _cap("swept", *args)  # bodies 2.5 m apart
    d = body_distance_swept(
        np.array([[0, 0.0]]),
        np.array([0.0]),
        np.array([[0, 0.0]]),
        np.array([0.0]),
        np.array([[0, 7.5]]),
        np.array([0.0]),
        np.array([[0, 7.5]]),
        np.array([0.0]),
        length=L,
    )
    assert d[0, 0] == pytest.approx(2.5)


def test_head_on_pass_between_samples():
    # pursuer northbound x=0 from y=0 to 20; evader southbound x=3.2 from y=25 to 5
    args = ((0, 0), 0, (0, 20), 0, (3.2, 25), 180, (3.2, 5), 180)
    assert not _cap("point", *args)  # 25.2 m and 15.3 m at the two samples
    assert _cap("swept", *args)  # the bodies pass 3.2 m apart at tau ~ 0.6
    # the same pass 6 m apart laterally is no capture under either rule
    far = ((0, 0), 0, (0, 20), 0, (6.0, 25), 180, (6.0, 5), 180)
    assert not _cap("point", *far) and not _cap("swept", *far)


def test_point_rule_at_the_sample():
    assert not _cap(
        "point", (0, 0), 0, (0, 0), 0, (3, 4.0), 0, (3, 4.0), 0
    )  # exactly 5 m: not within
    assert not _cap("point", (0, 0), 0, (0, 0), 0, (3, 4.01), 0, (3, 4.01), 0)
    assert _cap("point", (0, 0), 0, (0, 0), 0, (3, 3.9), 0, (3, 3.9), 0)


def test_segment_distance_cases():
    a0, a1 = np.array([0.0, 0.0]), np.array([10.0, 0.0])
    assert segment_distance(a0, a1, np.array([5.0, 3.0]), np.array([5.0, 8.0])) == pytest.approx(
        3.0
    )
    assert segment_distance(a0, a1, np.array([5.0, -1.0]), np.array([5.0, 1.0])) == 0.0  # crossing
    assert segment_distance(a0, a1, np.array([13.0, 4.0]), np.array([20.0, 4.0])) == pytest.approx(
        5.0
    )


def test_reward_eq14_hand_computed():
    r = pursuit_rewards(
        step=10,
        targets=np.array([0, 0, 1, -1]),
        captured_now=np.array([True, False]),
        d_prev=np.array([50.0, 40.0, 30.0, 0.0]),
        d_now=np.array([45.0, 42.0, 20.0, 0.0]),
        capture_reward=400.0,
        time_penalty=0.02,
        distance_gain=5.0,
    )
    # group of evader 0 (pursuers 0 and 1) both get V; pursuer 2: -0.02*10 + 5*(30-20);
    # pursuer 3 has no target: the time term only
    assert r == pytest.approx([400.0, 400.0, 49.8, -0.2])


def test_reward_moving_away_is_punished():
    r = pursuit_rewards(
        step=1,
        targets=np.array([0]),
        captured_now=np.array([False]),
        d_prev=np.array([10.0]),
        d_now=np.array([12.0]),
        capture_reward=400.0,
        time_penalty=0.02,
        distance_gain=5.0,
    )
    assert r[0] == pytest.approx(-0.02 - 10.0)


def test_reward_capture_of_another_group_and_step_zero():
    """Only the group whose own target is captured gets V; at t = 0 the time term is 0."""
    r = pursuit_rewards(
        step=0,
        targets=[1, 0],
        captured_now=[True, False],
        d_prev=[7.0, 3.0],
        d_now=[4.0, 3.5],
        capture_reward=400.0,
        time_penalty=0.02,
        distance_gain=5.0,
    )
    # pursuer 0 (target 1, free): 5 * (7 - 4); pursuer 1 (target 0, captured now): V
    assert r == [15.0, 400.0]


@pytest.mark.parametrize("rule", ["swept", "point"])
def test_capture_possible_never_rules_out_a_capture_and_rules_out_more_than_reach(rule):
    """capture_possible (the world's test before capture_matrix) says no only where
    capture_matrix finds no capture: random encounters of pursuers and evaders moving
    up to 25 m a step from a few metres to 60 m apart, at random headings. Its closest
    approach part rules out encounters the distance-travelled part lets through."""
    from pepcrl_tools.sim.capture import _may_come_within, capture_possible

    rng = np.random.default_rng(11)
    captures = ruled_out_late = 0
    for _ in range(1500):
        n, m = int(rng.integers(1, 5)), int(rng.integers(1, 4))
        p0 = rng.uniform(0, 60, (n, 2)).astype(np.float32)
        e0 = rng.uniform(0, 60, (m, 2)).astype(np.float32)
        p1 = (p0 + rng.uniform(-25, 25, (n, 2))).astype(np.float32)
        e1 = (e0 + rng.uniform(-25, 25, (m, 2))).astype(np.float32)
        pa0, pa1 = rng.uniform(0, 360, n), rng.uniform(0, 360, n)
        ea0, ea1 = rng.uniform(0, 360, m), rng.uniform(0, 360, m)
        d_min = float(rng.uniform(2, 8))
        hit = capture_matrix(
            rule,
            d_min=d_min,
            length=L,
            p_prev=p0,
            p_ang_prev=pa0,
            p_now=p1,
            p_ang_now=pa1,
            e_prev=e0,
            e_ang_prev=ea0,
            e_now=e1,
            e_ang_now=ea0 if rule == "point" else ea1,
        )
        lists = (p1.tolist(), p0.tolist(), e1.tolist(), e0.tolist())
        possible = capture_possible(d_min, L, *lists)
        if hit.any():
            captures += 1
            assert possible, "a capture the test ruled out"
        elif not possible and _may_come_within(d_min + 2 * L, *lists):
            ruled_out_late += 1
    assert captures > 50 and ruled_out_late > 100
