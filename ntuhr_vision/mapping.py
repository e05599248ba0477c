"""Occupancy mapping from stereo depth (the report's "3D environment reconstruction for
robot planning").

Each depth image is back-projected into the left optical frame, moved into ``map`` with the
camera pose (the base pose from odometry, its height and tilt included, composed with the
fixed camera-in-base transform), and classified by height above the floor ``z = 0``:

* a point higher than ``obstacle_min_height_m`` (and below ``obstacle_max_height_m``, the
  robot's own height: overhangs above it do not block a 450 mm robot) marks its cell
  **occupied**; a point below ``-drop_min_depth_m`` (a hole, a stair down) too;
* a floor point marks its cell **free**, and so does every cell its ray crosses *below*
  ``obstacle_min_height_m`` (a ray passing that low proves nothing blocking stands there; a
  ray passing higher only proves the cell holds nothing taller, so it leaves the cell alone,
  and the floor hidden behind a box stays unknown);
* cells never observed stay **unknown** (-1).

Evidence accumulates in log-odds (clamped, so the map can change its mind when something
moves); :meth:`OccupancyMapper.to_map` thresholds it into an
:class:`ntuhr_common.types.OccupancyMap` (0 free, 100 occupied, -1 unknown, or the
probability in between with ``trinary=False``).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from ntuhr_common.geometry import quaternion_to_matrix
from ntuhr_common.types import OccupancyMap, Pose2D
from ntuhr_vision.depth import StereoCamera, depth_to_points
from ntuhr_vision.errors import MappingError, VisionConfigError

# REP 103: optical frame (z forward, x right, y down) -> camera link (x forward, y left, z up)
_LINK_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation matrix R = Rz(yaw) Ry(pitch) Rx(roll) (REP 103 fixed-axis roll, pitch, yaw)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def pose_matrix(x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float) -> np.ndarray:
    """(4, 4) rigid transform from a position and a unit quaternion (normalised here)."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not (math.isfinite(n) and n > 1e-9) or not all(math.isfinite(v) for v in (x, y, z)):
        raise MappingError(f"pose ({x}, {y}, {z}) / quaternion ({qx}, {qy}, {qz}, {qw}) is not valid")
    T = np.eye(4)
    T[:3, :3] = quaternion_to_matrix((qx / n, qy / n, qz / n, qw / n))
    T[:3, 3] = (x, y, z)
    return T


def interpolate_pose(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """The rigid transform a fraction ``t`` in [0, 1] of the way from ``a`` to ``b`` (4, 4):
    position linear, rotation along the geodesic (axis-angle of a^-1 b scaled by t)."""
    t = min(max(float(t), 0.0), 1.0)
    rel = a[:3, :3].T @ b[:3, :3]
    angle = math.acos(min(max((np.trace(rel) - 1.0) / 2.0, -1.0), 1.0))
    out = np.eye(4)
    out[:3, 3] = (1.0 - t) * a[:3, 3] + t * b[:3, 3]
    if angle < 1e-9:
        out[:3, :3] = a[:3, :3]
        return out
    axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    norm = np.linalg.norm(axis)
    if norm < 1e-9:  # a half turn between two odometry samples: no sensible blend
        out[:3, :3] = (a if t < 0.5 else b)[:3, :3]
        return out
    k = axis / norm
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    th = t * angle
    out[:3, :3] = a[:3, :3] @ (np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * K @ K)
    return out


class PoseHistory:
    """Recent base poses by stamp, read back at any stamp between them.

    :meth:`pose_at` interpolates between the two poses around the stamp (when they are at
    most ``max_gap_s`` apart), else returns the nearest one within the tolerance. A stamp
    older than the newest clears the history (time went back: a bag loop, a sim reset).
    """

    def __init__(self, max_len: int = 400, max_gap_s: float = 0.25) -> None:
        self.max_len = max_len
        self.max_gap_s = max_gap_s
        self._stamps: list[int] = []
        self._poses: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self._stamps)

    def add(self, stamp_ns: int, pose: np.ndarray) -> None:
        if self._stamps and stamp_ns < self._stamps[-1]:
            self._stamps.clear()
            self._poses.clear()
        self._stamps.append(int(stamp_ns))
        self._poses.append(pose)
        if len(self._stamps) > self.max_len:
            drop = len(self._stamps) - self.max_len // 2
            del self._stamps[:drop]
            del self._poses[:drop]

    def pose_at(self, stamp_ns: int, tolerance_s: float) -> np.ndarray:
        """(4, 4) pose at ``stamp_ns``; MappingError when there is none near enough."""
        stamps, poses = self._stamps, self._poses
        if not stamps:
            raise MappingError("no odometry received on /odom yet")
        i = bisect.bisect_left(stamps, stamp_ns)
        if 0 < i < len(stamps) and (stamps[i] - stamps[i - 1]) * 1e-9 <= max(tolerance_s, self.max_gap_s):
            a = (stamp_ns - stamps[i - 1]) / max(stamps[i] - stamps[i - 1], 1)
            return interpolate_pose(poses[i - 1], poses[i], a)
        j = min((j for j in (i - 1, i) if 0 <= j < len(stamps)), key=lambda j: abs(stamps[j] - stamp_ns))
        dt = abs(stamps[j] - stamp_ns) * 1e-9
        if dt > tolerance_s:
            raise MappingError(f"nearest odometry is {dt:.3f} s from the depth image (tolerance {tolerance_s} s)")
        return poses[j]


@dataclass(frozen=True)
class CameraMount:
    """Pose of the left camera link relative to ``base_link`` (the pelvis).

    xyz_m [m] (x forward, y left, z up); rpy_rad [rad] (a positive pitch looks down).
    NTUHR-II defaults: the URDF's ``left_camera_link`` in ``base_link`` with the neck at its
    standing pitch (25 deg down, which the walking controller holds): 4 cm ahead of the
    pelvis, 3 cm left (half the baseline), 15.2 cm above it.

    The camera pose in ``map`` is the base pose composed with this. A full (4, 4) base pose
    (odometry's position and orientation: the pelvis's height, its sway and tilt while
    walking) is used as it is; a planar :class:`Pose2D` puts ``base_link`` upright at
    ``base_height_m`` above the floor (NTUHR-II in its walking stance, knees bent: 0.24 m).
    """

    xyz_m: tuple[float, float, float] = (0.0399, 0.03, 0.1515)
    rpy_rad: tuple[float, float, float] = (0.0, math.radians(25.0), 0.0)
    base_height_m: float = 0.24

    def __post_init__(self) -> None:
        if len(self.xyz_m) != 3 or len(self.rpy_rad) != 3:
            raise VisionConfigError("camera mount needs xyz_m and rpy_rad of 3 values each")
        if not all(math.isfinite(v) for v in (*self.xyz_m, *self.rpy_rad, self.base_height_m)):
            raise VisionConfigError(f"camera mount {self.xyz_m} {self.rpy_rad} {self.base_height_m} is not finite")

    def base_matrix(self, base: Pose2D | np.ndarray) -> np.ndarray:
        """(4, 4) pose of ``base_link`` in ``map``: a full pose as given, a planar one upright."""
        if isinstance(base, Pose2D):
            T = np.eye(4)
            T[:3, :3] = rpy_matrix(0.0, 0.0, base.yaw)
            T[:3, 3] = (base.x, base.y, self.base_height_m)
            return T
        T = np.asarray(base, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise MappingError(f"a base pose must be a Pose2D or a finite (4, 4) matrix, got shape {T.shape}")
        return T

    def optical_in_map(self, base: Pose2D | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (3, 3) and position (3,) of the optical frame in ``map`` for a base pose."""
        T = self.base_matrix(base)
        r_cam = T[:3, :3] @ rpy_matrix(*self.rpy_rad) @ _LINK_FROM_OPTICAL
        pos = T[:3, 3] + T[:3, :3] @ np.asarray(self.xyz_m)
        return r_cam, pos


@dataclass(frozen=True)
class MapperConfig:
    """Grid geometry and evidence model of :class:`OccupancyMapper`."""

    resolution_m: float = 0.02  #: cell size [m]
    width_m: float = 6.0  #: map extent along x [m]
    height_m: float = 6.0  #: map extent along y [m]
    origin_x_m: float = -3.0  #: world x of the map's lower-left corner [m]
    origin_y_m: float = -3.0  #: world y of the map's lower-left corner [m]
    frame_id: str = "map"
    obstacle_min_height_m: float = 0.03  #: points higher than this above the floor block [m]
    obstacle_max_height_m: float = 0.60  #: points higher than this are ignored [m]
    drop_min_depth_m: float = 0.05  #: points lower than -this mark a drop-off [m]; 0 = off
    min_range_m: float = 0.15  #: ignore points nearer than this [m]
    max_range_m: float = 2.0  #: ignore points farther than this [m] (stereo error grows as Z^2)
    pixel_stride: int = 4  #: use every n-th pixel per image axis
    min_points_per_hit: int = 2  #: obstacle points a cell needs in one frame to count as hit
    log_odds_hit: float = 0.85  #: evidence added by a point in a cell
    log_odds_miss: float = 0.4  #: evidence removed by a ray through a cell
    log_odds_min: float = -2.0
    log_odds_max: float = 3.5
    occupied_threshold: float = 0.65  #: probability above which a cell is reported occupied
    free_threshold: float = 0.35  #: probability below which a cell is reported free

    def __post_init__(self) -> None:
        pos = ("resolution_m", "width_m", "height_m", "max_range_m", "log_odds_hit", "log_odds_miss")
        for name in pos:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise VisionConfigError(f"{name} {v} must be a positive number")
        if not 0 <= self.min_range_m < self.max_range_m:
            raise VisionConfigError(f"min_range_m {self.min_range_m} must lie in [0, max_range_m)")
        if not 0 < self.obstacle_min_height_m < self.obstacle_max_height_m:
            raise VisionConfigError("need 0 < obstacle_min_height_m < obstacle_max_height_m")
        if self.drop_min_depth_m < 0:
            raise VisionConfigError(f"drop_min_depth_m {self.drop_min_depth_m} must be >= 0")
        if self.pixel_stride < 1:
            raise VisionConfigError(f"pixel_stride {self.pixel_stride} must be >= 1")
        if self.min_points_per_hit < 1:
            raise VisionConfigError(f"min_points_per_hit {self.min_points_per_hit} must be >= 1")
        if not self.log_odds_min < 0 < self.log_odds_max:
            raise VisionConfigError("need log_odds_min < 0 < log_odds_max")
        if not 0 < self.free_threshold < 0.5 < self.occupied_threshold < 1:
            raise VisionConfigError("need 0 < free_threshold < 0.5 < occupied_threshold < 1")
        cells = (self.width_m / self.resolution_m) * (self.height_m / self.resolution_m)
        if cells > 25e6:
            raise VisionConfigError(f"a {self.width_m}x{self.height_m} m map at {self.resolution_m} m is "
                              f"{cells:.3g} cells: too large")


class OccupancyMapper:
    """Incremental log-odds occupancy grid fed with depth images and camera poses."""

    def __init__(self, config: MapperConfig | None = None, mount: CameraMount | None = None) -> None:
        self.config = config or MapperConfig()
        self.mount = mount or CameraMount()
        c = self.config
        self.cols = int(round(c.width_m / c.resolution_m))
        self.rows = int(round(c.height_m / c.resolution_m))
        self.log_odds = np.zeros((self.rows, self.cols), np.float32)
        self.observed = np.zeros((self.rows, self.cols), bool)
        self.frames = 0

    def reset(self) -> None:
        self.log_odds[:] = 0
        self.observed[:] = False
        self.frames = 0

    def _cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.config
        col = np.floor((x - c.origin_x_m) / c.resolution_m).astype(np.int64)
        row = np.floor((y - c.origin_y_m) / c.resolution_m).astype(np.int64)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        return row, col, inside

    def integrate(self, depth: np.ndarray, camera: StereoCamera, base: Pose2D | np.ndarray) -> dict[str, int]:
        """Add one depth image taken with the base at ``base`` (in the map frame): a (4, 4)
        pose of ``base_link`` (from odometry) or a planar pose (see :class:`CameraMount`).

        depth : (H, W) float32 [m], NaN = unknown. Returns counts of the points used
        (``points``, ``obstacle_points``, ``floor_points``) for diagnostics.
        """
        z = np.asarray(depth)
        if z.ndim != 2:
            raise MappingError(f"depth must be a 2-D image, got shape {z.shape}")
        if not np.issubdtype(z.dtype, np.floating):
            raise MappingError(f"depth must be float metres, got dtype {z.dtype}")
        c = self.config
        pts, _ = depth_to_points(z, camera, stride=c.pixel_stride)
        rng = np.linalg.norm(pts, axis=1)
        pts = pts[(rng >= c.min_range_m) & (rng <= c.max_range_m)]
        rot, origin = self.mount.optical_in_map(base)
        world = pts.astype(np.float64) @ rot.T + origin
        height = world[:, 2]
        obstacle = (height > c.obstacle_min_height_m) & (height < c.obstacle_max_height_m)
        if c.drop_min_depth_m > 0:
            obstacle |= height < -c.drop_min_depth_m
        floor = (np.abs(height) <= c.obstacle_min_height_m) | (
            (height < 0) & ~obstacle)
        keep = obstacle | floor
        world, obstacle = world[keep], obstacle[keep]

        # free space: sample each ray from the camera to its end point, stopping one cell short
        # of an obstacle (its own cell is a hit); a sample frees its cell only where the ray
        # passes below the obstacle height
        hits = np.zeros(self.rows * self.cols, bool)
        free = np.zeros(self.rows * self.cols, bool)
        if world.shape[0]:
            ox, oy, oz = origin
            dx, dy = world[:, 0] - ox, world[:, 1] - oy
            length = np.maximum(np.hypot(dx, dy), 1e-9)
            # the stretch of each ray below the obstacle height: fractions [start, stop]
            thr = c.obstacle_min_height_m
            wz = world[:, 2]
            start = np.where(wz < thr, np.clip((oz - thr) / np.maximum(oz - wz, 1e-9), 0.0, 1.0), 1.0)
            if oz <= thr:
                start[:] = 0.0
            stop = np.where(obstacle, 1.0 - c.resolution_m / length, 1.0)
            span = np.maximum(stop - start, 0.0) * length  # [m]
            step = 0.5 * c.resolution_m
            n = int(np.ceil(span.max() / step)) + 1
            frac = start[:, None] + np.arange(n)[None, :] * (step / length)[:, None]  # (N, n)
            along = (frac <= stop[:, None]) & (span[:, None] > 0)
            sx = ox + frac * dx[:, None]
            sy = oy + frac * dy[:, None]
            r, col, inside = self._cells(sx[along], sy[along])
            free[(r * self.cols + col)[inside]] = True
            r, col, inside = self._cells(world[obstacle, 0], world[obstacle, 1])
            # an isolated wrong match must not raise an obstacle: a hit needs several points
            counts = np.bincount((r * self.cols + col)[inside], minlength=hits.size)
            hits = counts >= c.min_points_per_hit
        free &= ~hits
        lo = self.log_odds.reshape(-1)
        lo[hits] += np.float32(c.log_odds_hit)
        lo[free] -= np.float32(c.log_odds_miss)
        np.clip(lo, c.log_odds_min, c.log_odds_max, out=lo)
        obs = self.observed.reshape(-1)
        obs |= hits | free
        self.frames += 1
        return {"points": int(world.shape[0]), "obstacle_points": int(obstacle.sum()),
                "floor_points": int((~obstacle).sum()), "hit_cells": int(hits.sum()),
                "free_cells": int(free.sum())}

    def probability(self) -> np.ndarray:
        """(rows, cols) float32 occupancy probability (0.5 where unobserved)."""
        return (1.0 / (1.0 + np.exp(-self.log_odds))).astype(np.float32)

    def to_map(self, trinary: bool = True) -> OccupancyMap:
        """The grid as an OccupancyMap (row 0 at origin_y, the bottom)."""
        c = self.config
        p = self.probability()
        if trinary:
            data = np.full(p.shape, -1, np.int8)
            data[p >= c.occupied_threshold] = 100
            data[p <= c.free_threshold] = 0
        else:
            data = np.rint(p * 100).astype(np.int8)
        data[~self.observed] = -1
        return OccupancyMap(data=data, resolution=c.resolution_m, origin_x=c.origin_x_m,
                            origin_y=c.origin_y_m, frame_id=c.frame_id)
