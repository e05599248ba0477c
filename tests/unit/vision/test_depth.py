"""Triangulation: Z = f B / d, point clouds, the camera model from camera_info."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_vision.calibration import ideal_camera_infos, stereo_camera
from ntuhr_vision.depth import StereoCamera, depth_to_points, disparity_to_depth
from ntuhr_vision.errors import CameraInfoError, InvalidImageError
from ntuhr_vision.matching import MatcherConfig, compute_disparity
from ntuhr_vision.synthetic import plane_pair

pytestmark = pytest.mark.unit

CAM = StereoCamera()  # NTUHR-II head: f = 277.13 px, B = 0.06 m


@settings(max_examples=50, deadline=None)
@given(st.floats(0.5, 200.0))
def test_depth_is_f_b_over_d(d: float) -> None:
    z = disparity_to_depth(np.full((2, 3), d, np.float32), CAM)
    assert np.allclose(z, CAM.fx * CAM.baseline_m / d, rtol=1e-5)
    assert CAM.disparity_of(float(z[0, 0])) == pytest.approx(d, rel=1e-4)


def test_invalid_disparities_are_nan() -> None:
    d = np.array([[np.nan, 0.0, -3.0, np.inf, 10.0]], np.float32)
    z = disparity_to_depth(d, CAM)
    assert np.isnan(z[0, :4]).all() and z[0, 4] == pytest.approx(CAM.fx * 0.06 / 10)
    assert np.isnan(disparity_to_depth(d, CAM, max_depth_m=1.0)[0, 4])


def test_depth_resolution_matches_table_4_scale() -> None:
    # the report: about 5 mm per pixel around 0.3-0.6 m, about 5 cm around 1.5 m
    assert CAM.depth_resolution(0.4) == pytest.approx(0.0096, abs=0.001)
    assert 0.1 < CAM.depth_resolution(1.5) < 0.15
    assert CAM.depth_of(CAM.disparity_of(0.8)) == pytest.approx(0.8)


def test_points_back_project_through_the_pinhole() -> None:
    z = np.full((240, 320), np.nan, np.float32)
    z[119, 159] = 2.0  # just left/above the principal point
    z[0, 0] = 1.0
    pts, _ = depth_to_points(z, CAM)
    assert pts.shape == (2, 3)
    assert pts[0] == pytest.approx([(0 - CAM.cx) / CAM.fx, (0 - CAM.cy) / CAM.fy, 1.0], abs=1e-6)
    assert pts[1] == pytest.approx([-0.5 * 2 / CAM.fx, -0.5 * 2 / CAM.fy, 2.0], abs=1e-6)


def test_points_carry_colours_and_stride() -> None:
    z = np.ones((8, 10), np.float32)
    rgb = np.zeros((8, 10, 3), np.uint8)
    rgb[..., 0] = np.arange(10)
    cam = StereoCamera(width=10, height=8, cx=4.5, cy=3.5)
    pts, col = depth_to_points(z, cam, stride=2, colors=rgb)
    assert pts.shape == (20, 3) and col.shape == (20, 3)
    assert col[:5, 0].tolist() == [0, 2, 4, 6, 8]


def test_a_matched_plane_comes_back_at_its_depth() -> None:
    depth_m = 0.5
    pair = plane_pair(CAM.disparity_of(depth_m), rng=np.random.default_rng(1))
    res = compute_disparity(pair.left, pair.right, MatcherConfig(num_disparities=48))
    z = disparity_to_depth(res.disparity, CAM)
    assert np.nanmedian(z[:, 60:]) == pytest.approx(depth_m, rel=0.01)


def test_camera_from_camera_info_and_its_errors() -> None:
    left, right = ideal_camera_infos(baseline_m=0.06)
    cam = stereo_camera(left, right)
    assert cam.baseline_m == pytest.approx(0.06) and cam.fx == pytest.approx(277.13)
    with pytest.raises(CameraInfoError, match="baseline"):
        StereoCamera.from_projections(left.p, left.p, 320, 240)
    with pytest.raises(CameraInfoError, match="no focal length"):
        StereoCamera.from_projections(np.zeros((3, 4)), right.p, 320, 240)
    with pytest.raises(CameraInfoError, match="must be positive"):
        StereoCamera(baseline_m=0.0)
    with pytest.raises(InvalidImageError, match="2-D"):
        disparity_to_depth(np.zeros(5), CAM)


def test_scaled_camera_keeps_the_field_of_view() -> None:
    half = CAM.scaled(160, 120)
    assert half.fx == pytest.approx(CAM.fx / 2)
    assert math.atan(half.width / 2 / half.fx) == pytest.approx(math.radians(30), abs=1e-3)


@pytest.mark.parametrize("cx_left, cx_right", [(159.5, 165.0), (165.0, 159.5)])
def test_unequal_principal_points_triangulate_to_the_projected_point(cx_left: float, cx_right: float) -> None:
    # a geometric construction: project known points with the two rectified P matrices
    # (ROS camera_info: P_right[0, 3] = -f B), measure d = u_left - u_right, triangulate back
    f, b = 277.13, 0.06
    p_left = np.array([[f, 0, cx_left, 0], [0, f, 119.5, 0], [0, 0, 1, 0]])
    p_right = np.array([[f, 0, cx_right, -f * b], [0, f, 119.5, 0], [0, 0, 1, 0]])
    cam = StereoCamera.from_projections(p_left, p_right, 320, 240)
    assert cam.doffs == pytest.approx(cx_right - cx_left)
    for x, y, z in [(0.1, -0.05, 0.4), (-0.2, 0.1, 1.0), (0.0, 0.0, 2.0)]:
        ul, vl, wl = p_left @ np.array([x, y, z, 1.0])
        ur = (p_right @ np.array([x, y, z, 1.0]))[0] / wl
        d = ul / wl - ur
        assert cam.depth_of(d) == pytest.approx(z, rel=1e-9)
        assert cam.disparity_of(z) == pytest.approx(d, rel=1e-9)
        disp = np.full((240, 320), np.nan, np.float32)
        u, v = round(ul / wl), round(vl / wl)
        disp[v, u] = d
        depth = disparity_to_depth(disp, cam)
        assert depth[v, u] == pytest.approx(z, rel=1e-5)
        pts, _ = depth_to_points(depth, cam)
        assert pts[0, 2] == pytest.approx(z, rel=1e-5)
