"""Rectification: full (from calibration) and the residual vertical offset (report Fig. 11).

Two cameras mounted side by side on a small humanoid's head are never exactly aligned; the
report removes the remaining vertical misalignment by **block matching** textured blocks
of the left image against the right image over a 2-D search window (horizontal: the
disparity range; vertical: +- ``max_offset_px``), **projecting** each block's best match
onto the vertical axis, and taking the **median** of those vertical offsets, which is
robust to the blocks that matched the wrong thing. The right image is then shifted by that
offset. With a calibration, :class:`RectificationMaps` undistorts and rectifies both
images exactly (``cv2.initUndistortRectifyMap``); the vertical-offset check still tells how
well the calibration holds.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ntuhr_vision.calibration import CameraInfoData
from ntuhr_vision.errors import (
    CameraInfoError,
    InvalidImageError,
    RectificationError,
    VisionConfigError,
)


@dataclass(frozen=True)
class OffsetConfig:
    """Parameters of :func:`estimate_vertical_offset`."""

    block_px: int = 16  #: side of the matched blocks [px]
    grid_step_px: int = 24  #: spacing of the candidate blocks [px]
    max_offset_px: int = 8  #: vertical search either side [px]
    max_disparity_px: int = 64  #: horizontal search to the left [px]
    min_std: float = 8.0  #: blocks flatter than this (grey-level std) are skipped
    min_blocks: int = 5  #: fewer confident blocks than this -> RectificationError
    max_score: float = 0.2  #: reject matches with normalised SSD above this (0 = identical)
    #: reject ambiguous blocks: best score not below ``ambiguity_ratio`` x the best score of the matches
    #: more than one pixel away from it (a repeated pattern matches in several places); 1 = off
    ambiguity_ratio: float = 0.7

    def __post_init__(self) -> None:
        if not 4 <= self.block_px <= 128:
            raise VisionConfigError(f"block_px {self.block_px} must lie in 4..128")
        if self.grid_step_px < 1:
            raise VisionConfigError(f"grid_step_px {self.grid_step_px} must be >= 1")
        if not 1 <= self.max_offset_px <= 64:
            raise VisionConfigError(f"max_offset_px {self.max_offset_px} must lie in 1..64")
        if self.max_disparity_px < 0:
            raise VisionConfigError(f"max_disparity_px {self.max_disparity_px} must be >= 0")
        if self.min_blocks < 1:
            raise VisionConfigError(f"min_blocks {self.min_blocks} must be >= 1")
        if not 0.0 < self.ambiguity_ratio <= 1.0:
            raise VisionConfigError(f"ambiguity_ratio {self.ambiguity_ratio} must lie in (0, 1]")


@dataclass(frozen=True)
class VerticalOffset:
    """Estimated vertical offset: right row = left row + ``offset_px``.

    offset_px [px] (sub-pixel), spread_px = median absolute deviation of the per-block
    offsets [px], blocks = number of blocks that voted.
    """

    offset_px: float
    spread_px: float
    blocks: int


def _gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    return img


def estimate_vertical_offset(left: np.ndarray, right: np.ndarray,
                             config: OffsetConfig | None = None) -> VerticalOffset:
    """Vertical misalignment of a stereo pair by block matching and the projected median.

    left, right : (H, W[, 3]) uint8, same size. For each textured left block, the best
    normalised-SSD match in the right image over rows ``+- max_offset_px`` and columns
    ``0 .. max_disparity_px`` to the left gives one vertical offset (refined to sub-pixel
    by a parabola along the vertical axis of the score); the result is their median. A block
    whose best match is not clearly better than every match more than one pixel away from it
    (``ambiguity_ratio``: a repeated pattern, a stripe) is rejected before it votes.
    """
    cfg = config or OffsetConfig()
    gl, gr = _gray(np.asarray(left)), _gray(np.asarray(right))
    if gl.shape != gr.shape:
        raise InvalidImageError(f"left {gl.shape} and right {gr.shape} images differ in size")
    if gl.dtype != np.uint8 or gr.dtype != np.uint8:
        raise InvalidImageError("vertical offset estimation needs uint8 images")
    h, w = gl.shape
    b, m, dmax = cfg.block_px, cfg.max_offset_px, cfg.max_disparity_px
    offsets: list[float] = []
    for y in range(m, h - b - m + 1, cfg.grid_step_px):
        for x in range(0, w - b + 1, cfg.grid_step_px):
            tpl = gl[y : y + b, x : x + b]
            if float(tpl.std()) < cfg.min_std:
                continue
            x0 = max(0, x - dmax)
            region = gr[y - m : y + b + m, x0 : x + b]
            if region.shape[1] < b:
                continue
            score = cv2.matchTemplate(region, tpl, cv2.TM_SQDIFF_NORMED)  # (2m+1, nx)
            iy, ix = np.unravel_index(int(np.argmin(score)), score.shape)
            best = float(score[iy, ix])
            if best > cfg.max_score:
                continue
            # reject ambiguous blocks: a match more than a pixel away almost as good
            if cfg.ambiguity_ratio < 1.0:
                others = score.copy()
                others[max(0, iy - 1) : iy + 2, max(0, ix - 1) : ix + 2] = np.inf
                if others.size > 9 and not best < cfg.ambiguity_ratio * float(others.min()):
                    continue
            col = score[:, ix]
            dy = float(iy)
            if 0 < iy < col.size - 1:
                denom = col[iy - 1] - 2 * col[iy] + col[iy + 1]
                if denom > 1e-9:
                    dy += float(np.clip(0.5 * (col[iy - 1] - col[iy + 1]) / denom, -0.5, 0.5))
            offsets.append(dy - m)
    if len(offsets) < cfg.min_blocks:
        raise RectificationError(
            f"only {len(offsets)} textured blocks matched (need {cfg.min_blocks}): "
            "not enough texture to estimate the vertical offset")
    arr = np.asarray(offsets)
    med = float(np.median(arr))
    return VerticalOffset(med, float(np.median(np.abs(arr - med))), int(arr.size))


def shift_vertical(image: np.ndarray, offset_px: float) -> np.ndarray:
    """Shift an image up by ``offset_px`` rows (sub-pixel, replicated border).

    Applied to the right image with the offset of :func:`estimate_vertical_offset`, it
    brings corresponding rows together.
    """
    h, w = image.shape[:2]
    mat = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -offset_px]], np.float32)
    return cv2.warpAffine(image, mat, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


class RectificationMaps:
    """Undistort-and-rectify lookup maps of a calibrated pair (camera_info with R and P)."""

    def __init__(self, left: CameraInfoData, right: CameraInfoData) -> None:
        if (left.width, left.height) != (right.width, right.height):
            raise CameraInfoError("left and right camera_info sizes differ")
        self.size = (left.width, left.height)
        self.maps = []
        for info in (left, right):
            if info.k[0, 0] <= 0:
                raise CameraInfoError(f"camera_info {info.camera_name!r} is uncalibrated (K[0,0] = 0)")
            mx, my = cv2.initUndistortRectifyMap(info.k, info.d, info.r, info.p[:, :3], self.size,
                                                 cv2.CV_32FC1)
            self.maps.append((mx, my))

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectified copies of a raw pair (same size as the calibration)."""
        for name, img in (("left", left), ("right", right)):
            if (img.shape[1], img.shape[0]) != self.size:
                raise InvalidImageError(
                    f"{name} image {img.shape[1]}x{img.shape[0]} does not match the "
                    f"{self.size[0]}x{self.size[1]} calibration")
        (lx, ly), (rx, ry) = self.maps
        return (cv2.remap(left, lx, ly, cv2.INTER_LINEAR),
                cv2.remap(right, rx, ry, cv2.INTER_LINEAR))

    @staticmethod
    def is_identity(left: CameraInfoData, right: CameraInfoData) -> bool:
        """True when the pair is already rectified (no distortion, R = I)."""
        return bool(not np.any(left.d) and not np.any(right.d)
                    and np.allclose(left.r, np.eye(3)) and np.allclose(right.r, np.eye(3))
                    and np.allclose(left.k, left.p[:, :3]) and np.allclose(right.k, right.p[:, :3]))
