"""The pinhole camera: the intrinsics every package means by "a camera".

``fx``, ``fy`` focal lengths [px], ``cx``, ``cy`` principal point [px] (pixel centres at
integer coordinates, so a 320x240 image has its centre at (159.5, 119.5)), ``width``,
``height`` [px]. A rectified stereo pair (the vision cores' ``StereoCamera``, the
simulation's ``HeadCameras``) is this plus a baseline. ``sensor_msgs/CameraInfo`` is read
into it by the nodes' conversions (:func:`ntuhr_bringup.validate.camera_intrinsics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PinholeCamera:
    """Pinhole intrinsics of one camera: fx, fy, cx, cy [px]; width, height [px]."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"camera {name} {getattr(self, name)} is not finite")
        if self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"focal lengths ({self.fx}, {self.fy}) px must be positive")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size {self.width}x{self.height} must be positive")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsic matrix, as ``sensor_msgs/CameraInfo.k``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view [deg]."""
        return math.degrees(2.0 * math.atan((self.width / 2.0) / self.fx))
