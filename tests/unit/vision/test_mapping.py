"""Occupancy mapping from depth + camera pose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.errors import ConfigError
from ntuhr_common.types import Pose2D
from ntuhr_vision.depth import StereoCamera
from ntuhr_vision.errors import MappingError
from ntuhr_vision.mapping import (
    CameraMount,
    MapperConfig,
    OccupancyMapper,
    PoseHistory,
    interpolate_pose,
    pose_matrix,
    rpy_matrix,
)
from ntuhr_vision.synthetic import raycast_depth

pytestmark = pytest.mark.unit

CAM = StereoCamera()
MOUNT = CameraMount(xyz_m=(0.0, 0.0, 0.18), rpy_rad=(0.0, math.radians(25.0), 0.0), base_height_m=0.24)


def render_depth(mount: CameraMount, base: Pose2D, box: tuple[float, float, float, float, float] | None
                 ) -> np.ndarray:
    return raycast_depth(CAM, mount, base, [box] if box is not None else [])


def test_mount_puts_the_camera_at_its_height_looking_down() -> None:
    rot, pos = MOUNT.optical_in_map(Pose2D(1.0, 2.0, math.pi / 2))
    assert pos == pytest.approx([1.0, 2.0, 0.42])
    forward = rot @ np.array([0.0, 0.0, 1.0])  # optical z in the map
    assert forward[1] == pytest.approx(math.cos(math.radians(25)), abs=1e-9)  # yaw 90: along +y
    assert forward[2] == pytest.approx(-math.sin(math.radians(25)), abs=1e-9)  # looking down
    assert np.allclose(rpy_matrix(0.1, 0.2, 0.3) @ rpy_matrix(0.1, 0.2, 0.3).T, np.eye(3))


def test_floor_is_free_box_is_occupied_behind_it_unknown() -> None:
    base = Pose2D(0.0, 0.0, 0.0)
    box = (0.8, 1.0, -0.1, 0.1, 0.15)
    depth = render_depth(MOUNT, base, box)
    mapper = OccupancyMapper(MapperConfig(resolution_m=0.02, max_range_m=2.5), MOUNT)
    for _ in range(3):
        stats = mapper.integrate(depth, CAM, base)
    assert stats["obstacle_points"] > 0 and stats["floor_points"] > 0
    m = mapper.to_map()
    assert m.data[m.world_to_cell(0.81, 0.0)] == 100  # the box's front face
    assert m.data[m.world_to_cell(0.6, 0.0)] == 0  # floor in front of it, seen
    assert m.data[m.world_to_cell(1.3, 0.0)] == -1  # floor hidden behind the box
    assert m.data[m.world_to_cell(-1.0, 0.0)] == -1  # behind the robot
    assert m.data[m.world_to_cell(0.6, 0.4)] == 0  # floor beside the box
    # only the box's cells are occupied
    occ_rows, occ_cols = np.nonzero(m.data == 100)
    xs = m.origin_x + (occ_cols + 0.5) * m.resolution
    ys = m.origin_y + (occ_rows + 0.5) * m.resolution
    assert xs.min() > 0.76 and xs.max() < 1.04 and np.abs(ys).max() < 0.14


def test_base_pose_moves_the_observations() -> None:
    base = Pose2D(0.5, -0.3, math.pi / 2)
    depth = render_depth(MOUNT, base, (0.4, 0.6, 0.5, 0.7, 0.2))
    mapper = OccupancyMapper(MapperConfig(), MOUNT)
    mapper.integrate(depth, CAM, base)
    mapper.integrate(depth, CAM, base)
    m = mapper.to_map()
    assert m.data[m.world_to_cell(0.5, 0.51)] == 100
    assert m.data[m.world_to_cell(0.5, 0.2)] == 0


def test_evidence_can_be_revised_when_the_box_leaves() -> None:
    base = Pose2D(0.0, 0.0, 0.0)
    mapper = OccupancyMapper(MapperConfig(), MOUNT)
    with_box = render_depth(MOUNT, base, (0.8, 1.0, -0.1, 0.1, 0.15))
    for _ in range(3):
        mapper.integrate(with_box, CAM, base)
    cell = mapper.to_map().world_to_cell(0.81, 0.0)
    assert mapper.to_map().data[cell] == 100
    empty = render_depth(MOUNT, base, None)
    for _ in range(12):
        mapper.integrate(empty, CAM, base)
    assert mapper.to_map().data[cell] == 0
    assert mapper.frames == 15


def test_nan_depth_leaves_everything_unknown() -> None:
    mapper = OccupancyMapper(MapperConfig(), MOUNT)
    stats = mapper.integrate(np.full((240, 320), np.nan, np.float32), CAM, Pose2D(0, 0, 0))
    assert stats["points"] == 0
    assert (mapper.to_map().data == -1).all()


def test_errors() -> None:
    mapper = OccupancyMapper()
    with pytest.raises(MappingError, match="2-D"):
        mapper.integrate(np.zeros(10, np.float32), CAM, Pose2D(0, 0, 0))
    with pytest.raises(MappingError, match="float"):
        mapper.integrate(np.zeros((4, 4), np.uint16), CAM, Pose2D(0, 0, 0))
    with pytest.raises(ConfigError, match="resolution_m"):
        MapperConfig(resolution_m=0)
    with pytest.raises(ConfigError, match="obstacle_min_height_m"):
        MapperConfig(obstacle_min_height_m=0.7)
    with pytest.raises(ConfigError, match="too large"):
        MapperConfig(width_m=1000, height_m=1000, resolution_m=0.01)
    with pytest.raises(ConfigError, match="not finite"):
        CameraMount(xyz_m=(0, 0, math.nan))


def _matrix(x: float, y: float, z: float, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(roll, pitch, yaw)
    T[:3, 3] = (x, y, z)
    return T


def test_a_full_base_pose_carries_its_height_and_tilt_to_the_camera() -> None:
    # upright at the nominal height: the same camera as the planar pose
    rot2, pos2 = MOUNT.optical_in_map(Pose2D(0.3, -0.2, 0.5))
    rot3, pos3 = MOUNT.optical_in_map(_matrix(0.3, -0.2, 0.24, yaw=0.5))
    assert np.allclose(rot2, rot3) and np.allclose(pos2, pos3)
    # the pelvis 3 cm lower and pitched 2 deg forward: the camera follows both
    rot, pos = MOUNT.optical_in_map(_matrix(0.0, 0.0, 0.21, pitch=math.radians(2.0)))
    forward = rot @ np.array([0.0, 0.0, 1.0])
    assert forward[2] == pytest.approx(-math.sin(math.radians(27.0)), abs=1e-9)
    assert pos[2] == pytest.approx(0.21 + 0.18 * math.cos(math.radians(2.0)), abs=1e-9)
    with pytest.raises(MappingError, match="4, 4"):
        MOUNT.optical_in_map(np.eye(3))


def test_a_floor_seen_from_a_lowered_pelvis_stays_free_when_the_pose_says_so() -> None:
    """The walking stance lowers the camera: mapped with the true (lowered) base pose the floor
    is free; mapped as if the camera stood at its nominal height, the far floor rises above
    the obstacle height and turns into a wall of false obstacles (the bug this guards)."""
    lowered = _matrix(0.0, 0.0, 0.24 - 0.03)
    depth = render_depth(MOUNT, lowered, None)  # raycast_depth takes the full pose too
    cfg = MapperConfig(obstacle_min_height_m=0.03, max_range_m=2.0)
    right = OccupancyMapper(cfg, MOUNT)
    wrong = OccupancyMapper(cfg, MOUNT)
    for _ in range(3):
        right.integrate(depth, CAM, lowered)
        wrong.integrate(depth, CAM, Pose2D(0.0, 0.0, 0.0))
    assert (right.to_map().data == 100).sum() == 0
    assert (right.to_map().data == 0).sum() > 1000
    assert (wrong.to_map().data == 100).sum() > 100


def test_poses_interpolate_along_position_and_rotation() -> None:
    a = _matrix(0.0, 0.0, 0.24, yaw=0.0)
    b = _matrix(0.1, 0.02, 0.22, pitch=0.1, yaw=0.4)
    assert np.allclose(interpolate_pose(a, b, 0.0), a) and np.allclose(interpolate_pose(a, b, 1.0), b)
    mid = interpolate_pose(a, b, 0.5)
    assert mid[:3, 3] == pytest.approx([0.05, 0.01, 0.23])
    R = mid[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    # half way along the geodesic: the same rotation from a to mid as from mid to b
    assert np.allclose(a[:3, :3].T @ R, R.T @ b[:3, :3], atol=1e-12)
    assert np.allclose(interpolate_pose(a, a, 0.3), a)


def test_pose_matrix_normalises_and_rejects_nonsense() -> None:
    T = pose_matrix(1.0, 2.0, 0.24, 0.0, 0.0, 2 * math.sin(0.25), 2 * math.cos(0.25))  # yaw 0.5, scaled
    assert np.allclose(T, _matrix(1.0, 2.0, 0.24, yaw=0.5))
    with pytest.raises(MappingError, match="not valid"):
        pose_matrix(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(MappingError, match="not valid"):
        pose_matrix(math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def test_pose_history_interpolates_between_odometry_and_refuses_stale_stamps() -> None:
    h = PoseHistory(max_len=8)
    with pytest.raises(MappingError, match="no odometry"):
        h.pose_at(0, 0.1)
    for k in range(5):  # 20 ms apart, moving 2 cm along x each
        h.add(k * 20_000_000, _matrix(0.02 * k, 0.0, 0.24))
    assert h.pose_at(30_000_000, 0.1)[0, 3] == pytest.approx(0.03)  # between two: interpolated
    assert h.pose_at(100_000_000, 0.1)[0, 3] == pytest.approx(0.08)  # after the newest: nearest
    with pytest.raises(MappingError, match="nearest odometry is 0.120 s"):
        h.pose_at(200_000_000, 0.1)
    for k in range(5, 12):
        h.add(k * 20_000_000, _matrix(0.02 * k, 0.0, 0.24))
    assert len(h) <= 8  # trimmed to the recent poses
    h.add(0, _matrix(0.0, 0.0, 0.24))  # time went back (a bag loop): the history starts over
    assert len(h) == 1
