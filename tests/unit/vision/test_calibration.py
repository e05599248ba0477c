"""Calibration round trip on synthetic checkerboard views, camera_info YAML round trip."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from ntuhr_vision.calibration import (
    CameraInfoData,
    board_points,
    calibrate_folder,
    calibrate_stereo,
    find_corners,
    find_image_pairs,
    ideal_camera_infos,
    load_camera_info,
    render_checkerboard,
    rotation_angle_deg,
    save_camera_info,
    stereo_camera,
)
from ntuhr_vision.errors import CalibrationError, CameraInfoError
from ntuhr_vision.rectify import RectificationMaps

pytestmark = pytest.mark.unit

K = np.array([[277.13, 0, 159.5], [0, 277.13, 119.5], [0, 0, 1]])
DIST = np.array([-0.05, 0.01, 0, 0, 0])
PATTERN, SQUARE = (7, 5), 0.03
BASELINE = 0.06


def _views(n: int, rng: np.random.Generator) -> tuple[list[np.ndarray], list[np.ndarray]]:
    lefts, rights = [], []
    centre = board_points(PATTERN, SQUARE).mean(axis=0)
    for _ in range(n):
        rvec = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        rot, _ = cv2.Rodrigues(rvec)
        tvec = np.array([rng.uniform(-0.08, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0.3, 0.45)])
        tvec = tvec - rot @ centre
        lefts.append(render_checkerboard(K, rvec, tvec, (320, 240), PATTERN, SQUARE, DIST))
        # the right camera sits BASELINE to the right: x_right = x_left - B
        rights.append(render_checkerboard(K, rvec, tvec + [-BASELINE, 0, 0], (320, 240), PATTERN,
                                          SQUARE, DIST))
    return lefts, rights


@pytest.fixture(scope="module")
def calibration():
    lefts, rights = _views(14, np.random.default_rng(0))
    return calibrate_stereo(lefts, rights, PATTERN, SQUARE), lefts, rights


def test_rendered_board_corners_are_found_where_projected() -> None:
    rvec, tvec = np.array([0.1, -0.2, 0.05]), np.array([-0.09, -0.06, 0.4])
    img = render_checkerboard(K, rvec, tvec, (320, 240), PATTERN, SQUARE)
    found = find_corners(img, PATTERN)
    truth, _ = cv2.projectPoints(board_points(PATTERN, SQUARE), rvec, tvec, K, None)
    assert found is not None
    assert np.abs(found - truth.reshape(-1, 2)).max() < 0.3


def test_stereo_calibration_recovers_the_rig(calibration) -> None:
    cal, _, _ = calibration
    assert cal.views_used >= 8
    assert cal.rms_stereo < 0.5
    assert cal.left.k[0, 0] == pytest.approx(277.13, rel=0.01)
    assert cal.left.k[0, 2] == pytest.approx(159.5, abs=3.0)
    assert cal.left.d[0] == pytest.approx(DIST[0], abs=0.03)
    assert cal.baseline_m == pytest.approx(BASELINE, rel=0.02)
    assert rotation_angle_deg(cal.rotation) < 1.0
    cam = stereo_camera(cal.left, cal.right)
    assert cam.baseline_m == pytest.approx(BASELINE, rel=0.02)


def test_rectified_views_have_corners_on_the_same_rows(calibration) -> None:
    cal, lefts, rights = calibration
    maps = RectificationMaps(cal.left, cal.right)
    rows = []
    for a, b in zip(lefts[:6], rights[:6], strict=True):
        ra, rb = maps.rectify(a, b)
        ca, cb = find_corners(ra, PATTERN), find_corners(rb, PATTERN)
        if ca is not None and cb is not None:
            rows.append(np.abs(ca[:, 1] - cb[:, 1]).max())
            assert np.all(ca[:, 0] - cb[:, 0] > 0)  # positive disparity
    assert rows and max(rows) < 0.5


def test_camera_info_yaml_round_trip(tmp_path, calibration) -> None:
    cal, _, _ = calibration
    path = save_camera_info(tmp_path / "cam" / "right.yaml", cal.right)
    doc = yaml.safe_load(path.read_text())
    # the camera_calibration_parsers layout
    assert doc["image_width"] == 320 and doc["projection_matrix"]["rows"] == 3
    assert doc["distortion_model"] == "plumb_bob" and len(doc["camera_matrix"]["data"]) == 9
    back = load_camera_info(path)
    for name in ("k", "d", "r", "p"):
        assert np.allclose(getattr(back, name), getattr(cal.right, name))
    assert back.camera_name == "right"


def test_calibrate_folder_reads_left_right_pairs(tmp_path) -> None:
    lefts, rights = _views(8, np.random.default_rng(4))
    for i, (a, b) in enumerate(zip(lefts, rights, strict=True)):
        cv2.imwrite(str(tmp_path / f"left_{i:02d}.png"), a)
        cv2.imwrite(str(tmp_path / f"right_{i:02d}.png"), b)
    assert len(find_image_pairs(tmp_path)) == 8
    cal = calibrate_folder(tmp_path, PATTERN, SQUARE)
    assert cal.baseline_m == pytest.approx(BASELINE, rel=0.03)


def test_calibration_errors(tmp_path) -> None:
    blank = [np.full((240, 320), 128, np.uint8)] * 6
    with pytest.raises(CalibrationError, match="found in both images of only 0"):
        calibrate_stereo(blank, blank, PATTERN, SQUARE)
    with pytest.raises(CalibrationError, match="6 left views but 5 right"):
        calibrate_stereo(blank, blank[:5], PATTERN, SQUARE)
    with pytest.raises(CalibrationError, match="no left/right image pairs"):
        calibrate_folder(tmp_path)
    (tmp_path / "bad.yaml").write_text("image_width: 3\n")
    with pytest.raises(CameraInfoError, match="image_height"):
        load_camera_info(tmp_path / "bad.yaml")
    (tmp_path / "bad2.yaml").write_text(
        "image_width: 3\nimage_height: 2\ncamera_matrix: {rows: 3, cols: 3, data: [1, 2]}\n")
    with pytest.raises(CameraInfoError, match="camera_matrix"):
        load_camera_info(tmp_path / "bad2.yaml")


def test_ideal_infos_are_an_identity_rectification() -> None:
    left, right = ideal_camera_infos()
    assert RectificationMaps.is_identity(left, right)
    assert right.p[0, 3] == pytest.approx(-277.13 * 0.06)
    with pytest.raises(CameraInfoError, match="size"):
        CameraInfoData(0, 240, np.eye(3))
