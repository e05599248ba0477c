"""The whole core pipeline on the simulated robot: PyBullet head pair -> disparity -> depth ->
occupancy map, checked against the renderer's depth buffer and the boxes placed in the world."""

from __future__ import annotations

import math

import numpy as np
import pybullet  # noqa: E402,F401
import pytest

from ntuhr_common.types import Pose2D  # noqa: E402
from ntuhr_vision.depth import StereoCamera, disparity_to_depth  # noqa: E402
from ntuhr_vision.mapping import CameraMount, MapperConfig, OccupancyMapper  # noqa: E402
from ntuhr_vision.matching import MatcherConfig, compute_disparity  # noqa: E402

pytestmark = [pytest.mark.unit, pytest.mark.slow]

BOXES = [((0.85, 0.0, 0.1), (0.2, 0.3, 0.2)), ((0.75, 0.45, 0.1), (0.2, 0.2, 0.2))]


@pytest.fixture(scope="module")
def views():
    from ntuhr_description.robot_model import matrix_to_rpy
    from ntuhr_description.sim import Simulation
    from ntuhr_description.world import Box

    out = []
    with Simulation() as sim:
        for centre, size in BOXES:
            sim.add_box(Box(centre, size))
        info = sim.camera_info()
        cam = StereoCamera(fx=info.fx, fy=info.fy, cx=info.cx, cy=info.cy, baseline_m=info.baseline_m,
                           width=info.width, height=info.height)
        # poses where the renderer draws the floor texture in both cameras (at larger yaws,
        # e.g. +-0.2..0.35 rad, one camera shows the untextured default plane: a sim issue)
        for x, y, yaw in ((0.0, 0.0, 0.0), (0.0, 0.2, 0.0), (0.0, 0.0, 0.1)):
            sim.reset_pose(x, y, yaw)
            link = sim.camera_poses()[0]  # left_camera_link in the world, x forward
            rb = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
            rel = rb.T @ (link[:3, 3] - np.array([x, y, 0.0]))
            mount = CameraMount(tuple(rel), tuple(matrix_to_rpy(rb.T @ link[:3, :3])), base_height_m=0.0)  # rel: from the floor
            left, right = sim.render_stereo()
            out.append((Pose2D(x, y, yaw), mount, left, right, sim.render_depth("left")))
    return cam, out


def test_depth_matches_the_renderer(views) -> None:
    cam, frames = views
    for _, _, left, right, truth in frames:
        res = compute_disparity(left, right, MatcherConfig())
        depth = disparity_to_depth(res.raw, cam)
        ok = np.isfinite(depth) & (truth < 3.0)
        assert ok.mean() > 0.6
        rel = np.abs(depth[ok] - truth[ok]) / truth[ok]
        assert np.median(rel) < 0.01 and np.mean(rel < 0.05) > 0.95


def test_map_shows_the_boxes_and_the_free_floor(views) -> None:
    cam, frames = views
    mapper = OccupancyMapper(MapperConfig(width_m=3.0, height_m=3.0, origin_x_m=-0.5, origin_y_m=-1.5))
    for base, mount, left, right, _ in frames:
        mapper.mount = mount
        depth = disparity_to_depth(compute_disparity(left, right, MatcherConfig()).raw, cam)
        mapper.integrate(depth, cam, base)
    m = mapper.to_map()
    occ_r, occ_c = np.nonzero(m.data == 100)
    xs = m.origin_x + (occ_c + 0.5) * m.resolution
    ys = m.origin_y + (occ_r + 0.5) * m.resolution

    def dist_to_boxes(x, y):
        d = np.full(np.shape(x), np.inf)
        for (cx, cy, _), (sx, sy, _) in BOXES:
            dx = np.maximum(np.abs(x - cx) - sx / 2, 0)
            dy = np.maximum(np.abs(y - cy) - sy / 2, 0)
            d = np.minimum(d, np.hypot(dx, dy))
        return d

    assert occ_r.size > 20
    assert np.mean(dist_to_boxes(xs, ys) < 0.06) > 0.95  # occupied cells are box cells
    # each box's face toward the robot is seen: occupied cells along most of its width
    for (cx, cy, _), (sx, sy, _) in BOXES:
        face = (np.abs(xs - (cx - sx / 2)) < 0.04) & (np.abs(ys - cy) < sy / 2)
        assert np.unique(np.round(ys[face] / m.resolution)).size > 0.6 * sy / m.resolution
    assert m.data[m.world_to_cell(0.5, 0.0)] == 0  # the floor in front of the robot is free
    assert m.data[m.world_to_cell(1.2, 0.0)] == -1  # hidden behind the first box


def test_a_surface_nearer_than_the_search_range_gives_no_depth_with_the_node_config() -> None:
    """A box face 0.2 m from the head cameras needs a disparity of ~83 px; the node searches 64.
    Without the uniqueness test half the image got depths anyway, all wrong (and the mapper
    turned them into obstacles behind the box); with the node's config nearly none are left,
    while a face at 0.5 m keeps its depth."""
    from ntuhr_description.sim import Simulation
    from ntuhr_description.world import Box
    from ntuhr_vision.stereo_node import PARAMETERS, matcher_config_from

    config = matcher_config_from({k: v[0] for k, v in PARAMETERS.items()})
    with Simulation() as sim:
        sim.add_box(Box((1.0, 0.0, 0.15), (0.2, 0.8, 0.3)))  # front face at x = 0.9
        info = sim.camera_info()
        fx, b = info.fx, info.baseline_m
        out = {}
        for gap in (0.2, 0.5):
            sim.reset_pose(0.9 - gap - 0.04, 0.0, 0.0)  # the camera 4 cm ahead of the pelvis
            left, right = sim.render_stereo()
            truth = fx * b / sim.render_depth("left")
            res = compute_disparity(left, right, config)
            ok = np.isfinite(res.raw) & np.isfinite(truth)
            out[gap] = (ok.mean(), float(np.mean(np.abs(res.raw[ok] - truth[ok]) > 2)) if ok.any() else 0.0)
    near_valid, near_bad = out[0.2]
    assert near_valid < 0.03 or near_bad < 0.05, out
    assert out[0.5][0] > 0.5 and out[0.5][1] < 0.05, out
