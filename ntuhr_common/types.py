"""Plain data types shared by the cores and the nodes.

Nothing here imports ``rclpy`` or a message package: the cores exchange these frozen
dataclasses and numpy arrays, and :mod:`ntuhr_bringup.conversions` converts them to and from
messages in exactly one place.

Conventions (REP 103): x forward, y left, z up, yaw counter-clockwise from +x [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

Side = Literal["left", "right"]
SIDES: tuple[str, str] = ("left", "right")


@dataclass(frozen=True)
class Pose2D:
    """A planar pose: position [m] and heading [rad] in some frame."""

    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.x, self.y, self.yaw)):
            raise ValueError(f"pose ({self.x}, {self.y}, {self.yaw}) is not finite")

    def as_tuple(self) -> tuple[float, float, float]:
        return (float(self.x), float(self.y), float(self.yaw))


@dataclass(frozen=True)
class Footstep:
    """One sole placement: the sole centre [m] and heading [rad] in the ``map`` frame."""

    side: Side
    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise ValueError(f"footstep side {self.side!r} is not 'left' or 'right'")
        if not all(math.isfinite(v) for v in (self.x, self.y, self.yaw)):
            raise ValueError(f"footstep ({self.x}, {self.y}, {self.yaw}) is not finite")

    def to_dict(self) -> dict[str, float | str]:
        return {"side": self.side, "x": float(self.x), "y": float(self.y), "yaw": float(self.yaw)}


@dataclass(frozen=True)
class OccupancyMap:
    """A 2-D occupancy grid with the semantics of ``nav_msgs/OccupancyGrid``.

    ``data`` is an (H, W) int8 array: -1 unknown, 0 free ... 100 occupied. Row 0 is the
    row nearest ``origin_y`` (the bottom of the map, y up), column 0 the one nearest
    ``origin_x``; cell (row, col) covers world x in ``origin_x + col * resolution`` plus one
    cell, y likewise. ``origin_yaw`` is carried but the cores assume 0.
    """

    data: np.ndarray
    resolution: float
    origin_x: float = 0.0
    origin_y: float = 0.0
    origin_yaw: float = 0.0
    frame_id: str = "map"

    def __post_init__(self) -> None:
        data = np.asarray(self.data)
        if data.ndim != 2 or data.size == 0:
            raise ValueError(f"occupancy data must be a non-empty 2-D array, got shape {data.shape}")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ValueError(f"map resolution {self.resolution} must be a positive number [m/cell]")
        if not all(math.isfinite(v) for v in (self.origin_x, self.origin_y, self.origin_yaw)):
            raise ValueError("map origin is not finite")
        if data.dtype != np.int8:
            if data.min() < -1 or data.max() > 100:
                raise ValueError("occupancy values must lie in -1..100")
            data = data.astype(np.int8)
        object.__setattr__(self, "data", data)

    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    def world_to_cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of the cell containing world point (x, y); may lie outside the map."""
        col = math.floor((x - self.origin_x) / self.resolution)
        row = math.floor((y - self.origin_y) / self.resolution)
        return row, col

    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        """World (x, y) [m] of the centre of cell (row, col)."""
        return (
            self.origin_x + (col + 0.5) * self.resolution,
            self.origin_y + (row + 0.5) * self.resolution,
        )

    def contains(self, x: float, y: float) -> bool:
        row, col = self.world_to_cell(x, y)
        return 0 <= row < self.height and 0 <= col < self.width

    def blocked(self, unknown_is_blocked: bool = True, threshold: int = 50) -> np.ndarray:
        """(H, W) bool array: True where a cell is occupied (>= threshold) or unknown."""
        occ = self.data >= threshold
        if unknown_is_blocked:
            occ |= self.data < 0
        return occ


@dataclass(frozen=True)
class FaceObservation:
    """One tracked face in one image.

    ``box`` is (x, y, w, h) in pixels, top-left origin; ``identity`` is a name or
    ``"unknown"``; ``confidence`` in [0, 1]; ``view`` the head-pose view label.
    """

    track_id: int
    box: tuple[int, int, int, int]
    identity: str = "unknown"
    confidence: float = 0.0
    view: str = "unknown"
    extra: dict[str, float] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if len(self.box) != 4 or self.box[2] < 0 or self.box[3] < 0:
            raise ValueError(f"face box {self.box} must be (x, y, w, h) with w, h >= 0")
        if not (0.0 <= self.confidence <= 1.0):
            raise ValueError(f"face confidence {self.confidence} must lie in [0, 1]")
        for name, text in (("identity", self.identity), ("view", self.view)):
            if not text or any(c in text for c in ";=\n"):
                raise ValueError(f"face {name} {text!r} must be non-empty, without ';', '=' or newlines")
