"""Triangulation: disparity to depth and point clouds (the NTUHR report, section 3, Table 4).

For a rectified pair with focal length ``f`` [px] and baseline ``B`` [m], a left pixel with
disparity ``d`` [px] lies at depth ``Z = f B / (d + doffs)`` [m] in the left optical frame
(REP 103: z forward, x right, y down); ``doffs = cx_right - cx_left`` is the principal-point
offset between the two rectified cameras (0 for ROS camera_info, non-zero for some
Middlebury sets, whose calib.txt gives it with this sign). With ``u_l = f X / Z + cx_l`` and
``u_r = f (X - B) / Z + cx_r``, ``d = u_l - u_r = f B / Z + cx_l - cx_r``, so
``Z = f B / (d - (cx_l - cx_r))``. One pixel
of disparity spans ``dZ = Z^2 / (f B)`` of depth: the depth resolution of Table 4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ntuhr_common.camera import PinholeCamera
from ntuhr_vision.errors import CameraInfoError, InvalidImageError

# NTUHR-II head cameras (shared robot numbers): 320x240, 60 deg HFOV, 6 cm baseline.
NTUHR_WIDTH = 320
NTUHR_HEIGHT = 240
NTUHR_FX = 277.13
NTUHR_CX = 159.5
NTUHR_CY = 119.5
NTUHR_BASELINE_M = 0.06


@dataclass(frozen=True)
class StereoCamera(PinholeCamera):
    """Rectified stereo geometry: the left (reference) camera's pinhole intrinsics and the pair's
    baseline.

    fx, fy [px]; cx, cy [px]; width, height [px] (:class:`~ntuhr_common.camera.PinholeCamera`,
    NTUHR-II head defaults); baseline_m [m] (> 0); doffs [px].
    """

    fx: float = NTUHR_FX
    fy: float = NTUHR_FX
    cx: float = NTUHR_CX
    cy: float = NTUHR_CY
    width: int = NTUHR_WIDTH
    height: int = NTUHR_HEIGHT
    baseline_m: float = NTUHR_BASELINE_M
    doffs: float = 0.0

    def __post_init__(self) -> None:
        try:
            super().__post_init__()
        except ValueError as exc:
            raise CameraInfoError(str(exc)) from None
        for name in ("baseline_m", "doffs"):
            if not math.isfinite(getattr(self, name)):
                raise CameraInfoError(f"camera {name} {getattr(self, name)} is not finite")
        if self.baseline_m <= 0:
            raise CameraInfoError(f"baseline {self.baseline_m} m must be positive")

    @classmethod
    def from_projections(cls, p_left: np.ndarray, p_right: np.ndarray, width: int,
                         height: int) -> StereoCamera:
        """From the rectified 3x4 projection matrices of camera_info (``P``).

        ROS convention: ``P_right[0, 3] = -fx' * B``, so ``B = -P_right[0, 3] / P_right[0, 0]``;
        the principal points of the two views may differ: ``doffs = cx_right - cx_left``, so that
        ``Z = fx B / (d + doffs) = fx B / (d - (cx_left - cx_right))`` (module docstring).
        """
        pl = np.asarray(p_left, float).reshape(3, 4)
        pr = np.asarray(p_right, float).reshape(3, 4)
        if pl[0, 0] <= 0 or pr[0, 0] <= 0:
            raise CameraInfoError("camera_info P has no focal length (P[0,0] <= 0): uncalibrated camera")
        baseline = -(pr[0, 3] - pl[0, 3]) / pr[0, 0]
        if not baseline > 0:
            raise CameraInfoError(
                f"right camera_info P[0,3] = {pr[0, 3]:.4g} gives baseline {baseline:.4g} m; "
                "expected P[0,3] = -fx * B < 0 for the right camera")
        return cls(fx=pl[0, 0], fy=pl[1, 1], cx=pl[0, 2], cy=pl[1, 2], baseline_m=baseline,
                   width=int(width), height=int(height), doffs=float(pr[0, 2] - pl[0, 2]))

    def scaled(self, width: int, height: int) -> StereoCamera:
        """The same rig seen at another image size (intrinsics scale with it)."""
        sx, sy = width / self.width, height / self.height
        return StereoCamera(fx=self.fx * sx, fy=self.fy * sy, cx=(self.cx + 0.5) * sx - 0.5,
                            cy=(self.cy + 0.5) * sy - 0.5, width=int(width), height=int(height),
                            baseline_m=self.baseline_m, doffs=self.doffs * sx)

    def depth_of(self, disparity_px: float) -> float:
        """Z [m] of one disparity [px] (inf for d + doffs <= 0)."""
        d = disparity_px + self.doffs
        return self.fx * self.baseline_m / d if d > 0 else math.inf

    def disparity_of(self, depth_m: float) -> float:
        """Disparity [px] of a depth [m]."""
        return self.fx * self.baseline_m / depth_m - self.doffs

    def depth_resolution(self, depth_m: float) -> float:
        """Depth spanned by one pixel of disparity at ``depth_m``: Z^2 / (f B) [m]."""
        return depth_m * depth_m / (self.fx * self.baseline_m)


def disparity_to_depth(disparity: np.ndarray, camera: StereoCamera, *, min_disparity: float = 0.0,
                       max_depth_m: float = math.inf) -> np.ndarray:
    """Depth map from a disparity map.

    disparity : (H, W) float [px], NaN / <= min_disparity = no estimate.
    Returns (H, W) float32 [m]; NaN where there is no estimate or the depth exceeds max_depth_m.
    """
    d = np.asarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise InvalidImageError(f"disparity must be a 2-D array, got shape {d.shape}")
    ds = d + np.float32(camera.doffs)
    valid = np.isfinite(d) & (d > min_disparity) & (ds > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.float32(camera.fx * camera.baseline_m) / ds
    valid &= z <= max_depth_m
    return np.where(valid, z, np.float32(np.nan)).astype(np.float32)


def depth_to_points(depth: np.ndarray, camera: StereoCamera, *, stride: int = 1,
                    colors: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Back-project a depth map to 3-D points in the left optical frame.

    depth : (H, W) float32 [m], NaN = none; stride : keep every stride-th pixel per axis;
    colors : optional (H, W, 3) uint8. Returns points (N, 3) float32 [m] (x right, y down,
    z forward) of the finite pixels, row-major, and their (N, 3) colours (or None).
    """
    z = np.asarray(depth, dtype=np.float32)
    if z.ndim != 2:
        raise InvalidImageError(f"depth must be a 2-D array, got shape {z.shape}")
    if colors is not None and colors.shape[:2] != z.shape:
        raise InvalidImageError(f"colour image {colors.shape} and depth {z.shape} differ in size")
    if stride < 1:
        raise InvalidImageError(f"stride {stride} must be >= 1")
    scale_x = z.shape[1] / camera.width
    scale_y = z.shape[0] / camera.height
    cam = camera if (scale_x, scale_y) == (1.0, 1.0) else camera.scaled(z.shape[1], z.shape[0])
    zs = z[::stride, ::stride]
    vs, us = np.mgrid[0 : z.shape[0] : stride, 0 : z.shape[1] : stride]
    ok = np.isfinite(zs)
    zz = zs[ok]
    x = (us[ok] - cam.cx) * zz / cam.fx
    y = (vs[ok] - cam.cy) * zz / cam.fy
    pts = np.stack([x, y, zz], axis=1).astype(np.float32)
    col = None
    if colors is not None:
        col = np.asarray(colors)[::stride, ::stride][ok]
    return pts, col
