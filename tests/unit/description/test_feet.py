"""The one footstep-feasibility module: limits, sole rectangles, their gap, the two clearances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.types import Footstep
from ntuhr_description.feet import (
    PLANNER_SOLE_CLEARANCE_M,
    SOLE_LENGTH_M,
    SOLE_WIDTH_M,
    WALKER_SOLE_CLEARANCE_M,
    FootstepLimits,
    sole_corners,
    soles_gap,
)
from ntuhr_description.robot_model import load_model

pytestmark = pytest.mark.unit


def test_sole_size_is_the_urdfs_and_the_clearances_are_ordered():
    for robot in ("ntuhr2",):
        assert (SOLE_LENGTH_M, SOLE_WIDTH_M) == load_model(robot).dimensions.sole_size_m[:2]
    lim = FootstepLimits()
    assert (lim.sole_length_m, lim.sole_width_m) == (0.10, 0.06)
    # the planner leaves more than the walker checks, so its plans pass the walker's check
    assert PLANNER_SOLE_CLEARANCE_M > WALKER_SOLE_CLEARANCE_M > 0


def test_sole_corners_of_footsteps_and_pose_rows_agree():
    steps = [Footstep("left", 0.1, 0.04, 0.3), Footstep("right", -0.2, -0.04, -2.0)]
    a = sole_corners(steps)
    b = sole_corners(np.array([[s.x, s.y, s.yaw] for s in steps]))
    assert a.shape == (2, 4, 2) and np.array_equal(a, b)
    # a sole at the origin, heading 90 deg: its toe corners lie at y = +L/2
    c = sole_corners([(0.0, 0.0, math.pi / 2)], 0.10, 0.06)[0]
    assert c[0] == pytest.approx([-0.03, 0.05]) and c[3] == pytest.approx([0.03, 0.05])


def test_soles_gap_of_parallel_soles_and_of_an_overlap():
    a, b = sole_corners([(0.0, 0.0, 0.0), (0.0, 0.08, 0.0)])
    assert soles_gap(a, b) == pytest.approx(0.08 - SOLE_WIDTH_M)
    a, b = sole_corners([(0.0, 0.0, 0.0), (0.0, 0.05, 0.0)])
    assert soles_gap(a, b) == pytest.approx(0.05 - SOLE_WIDTH_M)  # 10 mm overlap: -0.01


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_forward_m": 0.0}, "max_forward_m"),
        ({"min_width_m": 0.2}, "min_width_m"),
        ({"max_turn_rad": 2.0}, "max_turn_rad"),
    ],
)
def test_walker_reach_limits_validate(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FootstepLimits(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"step_max1_m": 0.08, "step_max2_m": 0.06}, "need L_max1 < L_max2"),
        ({"turn_max1_rad": 0.4}, "need theta_max1 < theta_max2"),
        ({"turn_max2_rad": 4.0}, "theta_max2 4.0 rad must be below pi"),
        ({"foot_separation_m": 0.05}, "less than the sole width"),
        ({"sole_length_m": -0.1}, "sole_length_m -0.1 must be a positive number"),
        ({"step_max1_m": math.nan}, "step_max1_m nan"),
        ({"first_side": "middle"}, "first_side 'middle'"),
    ],
)
def test_generator_bounds_validate(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        FootstepLimits(**kwargs)


def _gap_by_sampling(a: np.ndarray, b: np.ndarray, n: int = 200) -> float:
    """The gap of two rectangles the slow way: the nearest pair of boundary
    points (0.5 mm apart at most), 0 when a corner of one lies inside the other (they overlap) or edges cross."""
    def boundary(p):
        t = np.linspace(0, 1, n, endpoint=False)[:, None]
        return np.concatenate([p[i] + t * (p[(i + 1) % 4] - p[i]) for i in range(4)])

    def inside(pts, p):  # convex, corners in order: on the inner side of all four edges
        e = np.roll(p, -1, axis=0) - p
        cross = e[None, :, 0] * (pts[:, None, 1] - p[None, :, 1]) - e[None, :, 1] * (pts[:, None, 0] - p[None, :, 0])
        return ((cross >= 0).all(axis=1) | (cross <= 0).all(axis=1)).any()

    pa, pb = boundary(a), boundary(b)
    if inside(pa, b) or inside(pb, a):
        return 0.0
    return float(np.sqrt(((pa[:, None, :] - pb[None, :, :]) ** 2).sum(axis=2)).min())


def test_soles_gap_is_the_distance_between_the_soles() -> None:
    rng = np.random.default_rng(3)
    overlaps = 0
    for _ in range(40):
        a = sole_corners([Footstep("left", 0.0, 0.0, float(rng.uniform(-3, 3)))])[0]
        b = sole_corners([Footstep("right", *rng.normal(0, 0.07, 2), float(rng.uniform(-3, 3)))])[0]
        want = _gap_by_sampling(a, b)
        got = soles_gap(a, b)
        overlaps += want == 0
        if want == 0:  # overlapping: minus the penetration depth
            assert got <= 0
        else:  # the samples are <= 0.5 mm apart on the soles' edges: within that of the exact gap
            assert got == pytest.approx(want, abs=5e-4) and got <= want + 1e-12
    assert 5 <= overlaps <= 35
