"""The configuration space: obstacle inflation and footprint checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_common.types import OccupancyMap
from ntuhr_planning.grid import ConfigurationSpace, footprint_kernel, inflate

pytestmark = pytest.mark.unit


def test_unknown_cells_blocked_unless_asked() -> None:
    data = np.zeros((4, 5), dtype=np.int8)
    data[0, 4] = -1
    m = OccupancyMap(data=data, resolution=0.1, origin_x=-1.0, origin_y=2.0)
    assert not ConfigurationSpace(m, footprint_radius_m=0).point_free(-1.0 + 0.45, 2.05)
    assert ConfigurationSpace(m, footprint_radius_m=0, unknown_is_free=True).point_free(-1.0 + 0.45, 2.05)


def brute_inflate(blocked: np.ndarray, r: float) -> np.ndarray:
    """Exact definition: blocked if the disc at the cell centre overlaps an obstacle square."""
    out = blocked.copy()
    obs = np.argwhere(blocked)
    for rr, cc in np.ndindex(blocked.shape):
        if obs.size:
            gap = np.maximum(np.abs(obs - (rr, cc)) - 0.5, 0.0)
            if (np.hypot(gap[:, 0], gap[:, 1]) < r).any():
                out[rr, cc] = True
    return out


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    radius=st.floats(0.0, 4.0),
    density=st.floats(0.0, 0.2),
)
def test_inflate_equals_brute_force(seed: int, radius: float, density: float) -> None:
    rng = np.random.default_rng(seed)
    blocked = rng.random((14, 17)) < density
    np.testing.assert_array_equal(inflate(blocked, radius), brute_inflate(blocked, radius))


def test_one_cell_door_closes_for_a_wider_robot() -> None:
    wall = np.zeros((9, 9), dtype=bool)
    wall[:, 4] = True
    wall[4, 4] = False  # a door one cell wide
    assert not inflate(wall, 0.49)[4, 4]
    assert inflate(wall, 0.51)[4, 4]  # the robot is wider than the door


def test_kernel_is_symmetric_and_contains_centre() -> None:
    k = footprint_kernel(2.4)
    assert k.shape == (7, 7) and k[3, 3] == 1
    np.testing.assert_array_equal(k, k.T)
    np.testing.assert_array_equal(k, k[::-1])


@pytest.mark.parametrize(("radius", "match"), [(-1.0, "must be finite and >= 0"), (math.nan, "must be finite")])
def test_inflate_bad_radius(radius: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        inflate(np.zeros((3, 3), bool), radius)


def test_inflate_rejects_3d() -> None:
    with pytest.raises(ValueError, match="must be 2-D"):
        inflate(np.zeros((3, 3, 3), bool), 1.0)


def test_cspace_points_and_segments() -> None:

    data = np.zeros((20, 20), np.int8)
    data[:, 10] = 100
    cs = ConfigurationSpace(OccupancyMap(data, 0.1), footprint_radius_m=0.12)
    assert cs.point_free(0.5, 0.5)
    assert not cs.point_free(0.95, 0.5)  # within 0.12 m of the wall at x 1.0..1.1
    assert not cs.point_free(-0.1, 0.5)  # outside the map
    assert cs.segment_free((0.2, 0.2), (0.2, 1.8))
    assert not cs.segment_free((0.2, 0.2), (1.8, 0.2))
    with pytest.raises(ValueError, match="footprint radius -0.1"):
        ConfigurationSpace(OccupancyMap(data, 0.1), footprint_radius_m=-0.1)


def brute_point_free(blocked: np.ndarray, res: float, radius: float, x: float, y: float) -> bool:
    """The definition: the disc at (x, y) stays in the map and overlaps no obstacle square."""
    h, w = blocked.shape
    if min(x, y, w * res - x, h * res - y) < radius:  # the map's border is a wall
        return False
    for r, c in np.argwhere(blocked):
        dx = max(c * res - x, 0.0, x - (c + 1) * res)
        dy = max(r * res - y, 0.0, y - (r + 1) * res)
        if dx * dx + dy * dy < radius * radius:
            return False
    return True


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), radius=st.one_of(st.just(0.0), st.floats(0.01, 0.4)), res=st.sampled_from([0.05, 0.1, 0.25]))
def test_exact_footprint_check_equals_the_definition(seed: int, radius: float, res: float) -> None:

    rng = np.random.default_rng(seed)
    data = np.where(rng.random((12, 14)) < 0.1, 100, 0).astype(np.int8)
    cs = ConfigurationSpace(OccupancyMap(data, res), footprint_radius_m=radius)
    pts = rng.uniform(-0.1, 1.1, (200, 2)) * (14 * res, 12 * res)
    fast = cs.points_free(pts)
    scalar = cs.point_checker()
    for (x, y), f in zip(pts, fast, strict=True):
        truth = brute_point_free(cs.raw_blocked, res, radius, x, y) if radius > 0 else bool(
            0 <= x < 14 * res and 0 <= y < 12 * res and not cs.raw_blocked[int(y // res), int(x // res)]
        )
        assert f == truth and scalar(x, y) == truth, (x, y)
    # cell centres: `blocked` is the same test at the centres (except exact ties, where the
    # clearance equals the radius and rounding decides)
    rr, cc = np.indices(cs.shape)
    centres = np.stack([(cc + 0.5) * res, (rr + 0.5) * res], axis=-1)
    obs = np.argwhere(cs.raw_blocked)
    gap = np.full(cs.shape, np.inf)
    for r_, c_ in obs:
        g = np.hypot(np.maximum(np.abs(rr - r_) - 0.5, 0), np.maximum(np.abs(cc - c_) - 0.5, 0)) * res
        gap = np.minimum(gap, g)
    border = np.minimum(np.minimum(rr + 0.5, 12 - rr - 0.5), np.minimum(cc + 0.5, 14 - cc - 0.5)) * res
    clearance = np.minimum(gap, border)
    clear_cut = np.abs(clearance - radius) > 1e-9
    np.testing.assert_array_equal((~cs.points_free(centres))[clear_cut], cs.blocked[clear_cut])
