"""Occupancy mapping from depth + camera pose."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_bringup.datatypes import Pose2D
from ntuhr_vision.depth import StereoCamera
from ntuhr_vision.errors import ConfigError, MappingError
from ntuhr_vision.mapping import CameraMount, MapperConfig, OccupancyMapper, rpy_matrix
from ntuhr_vision.synthetic import raycast_depth

pytestmark = pytest.mark.unit

CAM = StereoCamera()
MOUNT = CameraMount(xyz_m=(0.0, 0.0, 0.42), rpy_rad=(0.0, math.radians(25.0), 0.0))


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
