"""Stereo calibration from checkerboard views, and camera_info YAML files.

Each camera is calibrated on its own (``cv2.calibrateCamera`` on the inner corners of a
checkerboard seen in several poses), then the extrinsics between the two are solved with
the intrinsics fixed (``cv2.stereoCalibrate``), and ``cv2.stereoRectify`` gives the
rectifying rotations ``R`` and projections ``P`` that ROS's camera_info carries. Files use the
YAML layout of ROS ``camera_calibration_parsers`` (``image_width``, ``camera_matrix: {rows,
cols, data}``, ``distortion_model``, ``distortion_coefficients``, ``rectification_matrix``,
``projection_matrix``), so ``camera_info_manager`` and ``ntuhr`` read each other's files.

:func:`render_checkerboard` draws a synthetic view of the board through a pinhole camera
(corners placed by ``cv2.projectPoints``), for tests and for trying the tools without a rig.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from ntuhr_vision.depth import NTUHR_BASELINE_M, NTUHR_CX, NTUHR_CY, NTUHR_FX, StereoCamera
from ntuhr_vision.errors import CalibrationError, CameraInfoError


@dataclass(frozen=True)
class CameraInfoData:
    """The calibration part of sensor_msgs/CameraInfo, as numpy arrays.

    k (3, 3) intrinsics [px]; d (n,) distortion; r (3, 3) rectifying rotation; p (3, 4)
    rectified projection (``p[0, 3] = -fx * B`` for the right camera).
    """

    width: int
    height: int
    k: np.ndarray
    d: np.ndarray = field(default_factory=lambda: np.zeros(5))
    r: np.ndarray = field(default_factory=lambda: np.eye(3))
    p: np.ndarray | None = None
    distortion_model: str = "plumb_bob"
    camera_name: str = "camera"

    def __post_init__(self) -> None:
        k = np.asarray(self.k, float).reshape(3, 3)
        r = np.asarray(self.r, float).reshape(3, 3)
        d = np.asarray(self.d, float).ravel()
        p = np.hstack([k, np.zeros((3, 1))]) if self.p is None else np.asarray(self.p, float).reshape(3, 4)
        if self.width <= 0 or self.height <= 0:
            raise CameraInfoError(f"camera_info size {self.width}x{self.height} must be positive")
        if not (np.isfinite(k).all() and np.isfinite(p).all() and np.isfinite(d).all()):
            raise CameraInfoError("camera_info matrices must be finite")
        object.__setattr__(self, "k", k)
        object.__setattr__(self, "r", r)
        object.__setattr__(self, "d", d)
        object.__setattr__(self, "p", p)

    def to_dict(self) -> dict:
        def mat(a: np.ndarray, rows: int, cols: int) -> dict:
            return {"rows": rows, "cols": cols, "data": [float(v) for v in np.ravel(a)]}

        return {
            "image_width": int(self.width),
            "image_height": int(self.height),
            "camera_name": self.camera_name,
            "camera_matrix": mat(self.k, 3, 3),
            "distortion_model": self.distortion_model,
            "distortion_coefficients": mat(self.d, 1, self.d.size),
            "rectification_matrix": mat(self.r, 3, 3),
            "projection_matrix": mat(self.p, 3, 4),
        }

    @classmethod
    def from_dict(cls, data: dict) -> CameraInfoData:
        def mat(key: str, shape: tuple[int, ...] | None) -> np.ndarray:
            try:
                block = data[key]
                arr = np.asarray(block["data"], float)
                rows, cols = int(block["rows"]), int(block["cols"])
            except (KeyError, TypeError, ValueError) as exc:
                raise CameraInfoError(f"camera_info YAML: bad or missing {key!r}") from exc
            if arr.size != rows * cols or (shape is not None and (rows, cols) != shape):
                raise CameraInfoError(f"camera_info YAML: {key} is {rows}x{cols} with {arr.size} values")
            return arr.reshape(rows, cols)

        try:
            width, height = int(data["image_width"]), int(data["image_height"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CameraInfoError("camera_info YAML: missing image_width / image_height") from exc
        return cls(width=width, height=height, k=mat("camera_matrix", (3, 3)),
                   d=mat("distortion_coefficients", None).ravel(),
                   r=mat("rectification_matrix", (3, 3)), p=mat("projection_matrix", (3, 4)),
                   distortion_model=str(data.get("distortion_model", "plumb_bob")),
                   camera_name=str(data.get("camera_name", "camera")))


def save_camera_info(path: str | Path, info: CameraInfoData) -> Path:
    """Write a camera_calibration_parsers YAML file; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(info.to_dict(), sort_keys=False, default_flow_style=None))
    return path


def load_camera_info(path: str | Path) -> CameraInfoData:
    """Read a camera_calibration_parsers YAML file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise CameraInfoError(f"cannot read camera_info {path}: {exc}") from exc
    if not isinstance(data, dict):
        raise CameraInfoError(f"{path} is not a camera_info YAML mapping")
    return CameraInfoData.from_dict(data)


def ideal_camera_infos(width: int = 320, height: int = 240, fx: float = NTUHR_FX,
                       cx: float = NTUHR_CX, cy: float = NTUHR_CY,
                       baseline_m: float = NTUHR_BASELINE_M) -> tuple[CameraInfoData, CameraInfoData]:
    """camera_info of an ideal rectified pair (no distortion), NTUHR-II defaults."""
    k = np.array([[fx, 0, cx], [0, fx, cy], [0, 0, 1]], float)
    p_l = np.hstack([k, np.zeros((3, 1))])
    p_r = p_l.copy()
    p_r[0, 3] = -fx * baseline_m
    return (CameraInfoData(width, height, k, p=p_l, camera_name="left"),
            CameraInfoData(width, height, k, p=p_r, camera_name="right"))


def stereo_camera(left: CameraInfoData, right: CameraInfoData) -> StereoCamera:
    """The rectified geometry (f, c, B) of a calibrated pair."""
    if (left.width, left.height) != (right.width, right.height):
        raise CameraInfoError(f"left {left.width}x{left.height} and right {right.width}x{right.height} "
                              "camera_info sizes differ")
    return StereoCamera.from_projections(left.p, right.p, left.width, left.height)


# --------------------------------------------------------------------------- checkerboards


def board_points(pattern: tuple[int, int], square_m: float) -> np.ndarray:
    """(N, 3) float32 inner-corner positions [m] on the board plane z = 0, OpenCV order."""
    cols, rows = pattern
    grid = np.zeros((rows * cols, 3), np.float32)
    grid[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    return grid


def render_checkerboard(k: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, size: tuple[int, int],
                        pattern: tuple[int, int] = (9, 6), square_m: float = 0.025,
                        dist: np.ndarray | None = None) -> np.ndarray:
    """Synthetic (H, W) uint8 view of a checkerboard with ``pattern`` inner corners.

    The board (one white square of margin around the squares) lies on z = 0 of its frame,
    posed by (rvec, tvec) in the camera. The four outer board corners are projected with
    ``cv2.projectPoints`` and the board texture warped through that homography; with
    ``dist`` the view is then distorted by remapping through ``cv2.undistortPoints``.
    """
    w, h = size
    cols, rows = pattern
    px = 40  # texture pixels per square
    nx, ny = cols + 1 + 2, rows + 1 + 2  # squares incl. one margin square each side
    tex = np.full((ny * px, nx * px), 255, np.uint8)
    for j in range(rows + 1):
        for i in range(cols + 1):
            if (i + j) % 2 == 0:
                tex[(j + 1) * px : (j + 2) * px, (i + 1) * px : (i + 2) * px] = 0
    # texture pixel (u, v) <-> board point ((u / px - 2) * s, (v / px - 2) * s): corner (0,0) at square 2
    corners_tex = np.array([[0, 0], [nx * px, 0], [nx * px, ny * px], [0, ny * px]], np.float32)
    board = np.array([[(u / px - 2) * square_m, (v / px - 2) * square_m, 0] for u, v in corners_tex],
                     np.float32)
    img_pts, _ = cv2.projectPoints(board, rvec, tvec, k, None)
    # texture pixel centres sit at integer coordinates, so its square edges lie at k*px - 0.5
    hom = cv2.getPerspectiveTransform(corners_tex - 0.5, img_pts.reshape(4, 2).astype(np.float32))
    img = cv2.warpPerspective(tex, hom, (w, h), flags=cv2.INTER_LINEAR, borderValue=128)
    if dist is not None and np.any(dist):
        # distorted pixel -> undistorted pixel, then sample the ideal image there
        grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)),
                        axis=2).reshape(-1, 1, 2)
        und = cv2.undistortPoints(grid, k, dist, P=k).reshape(h, w, 2)
        img = cv2.remap(img, und[..., 0], und[..., 1], cv2.INTER_LINEAR, borderValue=128)
    return img


def find_corners(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners (N, 2) float32 of a checkerboard, or None if not found."""
    if gray.ndim == 3:
        gray = cv2.cvtColor(gray, cv2.COLOR_RGB2GRAY)
    ok, corners = cv2.findChessboardCorners(
        gray, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not ok:
        return None
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), crit)
    return corners.reshape(-1, 2).astype(np.float32)


@dataclass(frozen=True)
class StereoCalibration:
    """Result of :func:`calibrate_stereo`.

    left, right : rectified camera_info; rotation (3, 3) and translation (3,) [m] of the
    right camera relative to the left (x_right = R x_left + T); rms_* reprojection errors [px].
    """

    left: CameraInfoData
    right: CameraInfoData
    rotation: np.ndarray
    translation: np.ndarray
    rms_left: float
    rms_right: float
    rms_stereo: float
    views_used: int

    @property
    def baseline_m(self) -> float:
        return float(np.linalg.norm(self.translation))


def calibrate_stereo(left_views: Sequence[np.ndarray], right_views: Sequence[np.ndarray],
                     pattern: tuple[int, int] = (9, 6), square_m: float = 0.025,
                     min_views: int = 5) -> StereoCalibration:
    """Calibrate a stereo pair from checkerboard image pairs.

    left_views, right_views : same-length sequences of (H, W) or (H, W, 3) uint8 images.
    Pairs where either image lacks the full board are skipped; at least ``min_views`` must
    remain. Per-camera intrinsics first (``cv2.calibrateCamera``), then the extrinsics with
    the intrinsics fixed (``cv2.stereoCalibrate``), then ``cv2.stereoRectify`` (alpha = 0).
    """
    if len(left_views) != len(right_views):
        raise CalibrationError(f"{len(left_views)} left views but {len(right_views)} right views")
    if not left_views:
        raise CalibrationError("no calibration views given")
    size = (left_views[0].shape[1], left_views[0].shape[0])
    obj = board_points(pattern, square_m)
    pts_l, pts_r = [], []
    for i, (a, b) in enumerate(zip(left_views, right_views, strict=True)):
        if (a.shape[1], a.shape[0]) != size or (b.shape[1], b.shape[0]) != size:
            raise CalibrationError(f"view {i} is not {size[0]}x{size[1]} in both cameras")
        ca, cb = find_corners(a, pattern), find_corners(b, pattern)
        if ca is not None and cb is not None:
            pts_l.append(ca)
            pts_r.append(cb)
    if len(pts_l) < min_views:
        raise CalibrationError(
            f"the {pattern[0]}x{pattern[1]} board was found in both images of only {len(pts_l)} "
            f"of {len(left_views)} pairs; need at least {min_views}")
    objs = [obj] * len(pts_l)
    flags = cv2.CALIB_FIX_K3
    rms_l, k1, d1, _, _ = cv2.calibrateCamera(objs, pts_l, size, None, None, flags=flags)
    rms_r, k2, d2, _, _ = cv2.calibrateCamera(objs, pts_r, size, None, None, flags=flags)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-6)
    rms_s, k1, d1, k2, d2, rot, trans, _, _ = cv2.stereoCalibrate(
        objs, pts_l, pts_r, k1, d1, k2, d2, size, criteria=crit, flags=cv2.CALIB_FIX_INTRINSIC)
    r1, r2, p1, p2, _, _, _ = cv2.stereoRectify(k1, d1, k2, d2, size, rot, trans, alpha=0,
                                                flags=cv2.CALIB_ZERO_DISPARITY)
    w, h = size
    left = CameraInfoData(w, h, k1, d1.ravel(), r1, p1, camera_name="left")
    right = CameraInfoData(w, h, k2, d2.ravel(), r2, p2, camera_name="right")
    return StereoCalibration(left, right, rot, trans.ravel(), float(rms_l), float(rms_r),
                             float(rms_s), len(pts_l))


_PAIR_RE = re.compile(r"^(left|right)[_-]?(.*)$", re.IGNORECASE)


def find_image_pairs(folder: str | Path) -> list[tuple[Path, Path]]:
    """Image pairs in a folder: ``left/NAME`` + ``right/NAME``, or ``left_NAME`` + ``right_NAME``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CalibrationError(f"{folder} is not a folder")
    exts = {".png", ".jpg", ".jpeg", ".bmp", ".pgm", ".ppm", ".tif", ".tiff"}
    pairs: list[tuple[Path, Path]] = []
    if (folder / "left").is_dir() and (folder / "right").is_dir():
        for lp in sorted((folder / "left").iterdir()):
            rp = folder / "right" / lp.name
            if lp.suffix.lower() in exts and rp.is_file():
                pairs.append((lp, rp))
        return pairs
    by_key: dict[str, dict[str, Path]] = {}
    for p in sorted(folder.iterdir()):
        m = _PAIR_RE.match(p.stem)
        if m and p.suffix.lower() in exts:
            by_key.setdefault(m.group(2), {})[m.group(1).lower()] = p
    return [(v["left"], v["right"]) for _, v in sorted(by_key.items()) if len(v) == 2]


def calibrate_folder(folder: str | Path, pattern: tuple[int, int] = (9, 6), square_m: float = 0.025,
                     min_views: int = 5) -> StereoCalibration:
    """:func:`calibrate_stereo` on the image pairs of a folder (see :func:`find_image_pairs`)."""
    pairs = find_image_pairs(folder)
    if not pairs:
        raise CalibrationError(f"no left/right image pairs found in {folder}")
    lefts, rights = [], []
    for lp, rp in pairs:
        a, b = cv2.imread(str(lp), cv2.IMREAD_GRAYSCALE), cv2.imread(str(rp), cv2.IMREAD_GRAYSCALE)
        if a is None or b is None:
            raise CalibrationError(f"cannot read {lp if a is None else rp}")
        lefts.append(a)
        rights.append(b)
    return calibrate_stereo(lefts, rights, pattern, square_m, min_views)


def rotation_angle_deg(rot: np.ndarray) -> float:
    """Angle [deg] of a rotation matrix."""
    c = (np.trace(rot) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))
