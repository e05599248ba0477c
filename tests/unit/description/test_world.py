"""The simulated world: textures, map cells merged into boxes, meshes, billboards."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ntuhr_common.types import OccupancyMap
from ntuhr_description.errors import SimulationError
from ntuhr_description.world import (
    WorldConfig,
    box_mesh,
    checker_texture,
    map_boxes,
    merge_cells,
    procedural_texture,
)

pytestmark = pytest.mark.unit


# ---- merging cells ---------------------------------------------------------------------
def _paint(rects, shape):
    count = np.zeros(shape, int)
    for r0, c0, r1, c1 in rects:
        count[r0:r1, c0:c1] += 1
    return count


@settings(max_examples=150, deadline=None)
@given(arrays(bool, st.tuples(st.integers(1, 14), st.integers(1, 14))),
       st.one_of(st.none(), st.integers(1, 5)))
def test_merged_rectangles_cover_the_mask_exactly(mask, max_cells):
    rects = merge_cells(mask, max_cells)
    count = _paint(rects, mask.shape)
    assert np.array_equal(count > 0, mask)  # union is the mask
    assert count.max(initial=0) <= 1  # no overlap
    for r0, c0, r1, c1 in rects:
        assert r0 < r1 and c0 < c1
        if max_cells is not None:
            assert r1 - r0 <= max_cells and c1 - c0 <= max_cells


def test_merging_makes_few_boxes():
    mask = np.zeros((40, 40), bool)
    mask[0, :] = mask[-1, :] = mask[:, 0] = mask[:, -1] = True  # a room's walls
    mask[10:20, 10:30] = True  # a table
    rects = merge_cells(mask)
    assert len(rects) <= 6
    assert np.array_equal(_paint(rects, mask.shape) > 0, mask)


def test_merge_cells_bad_input():
    with pytest.raises(ValueError, match="must be 2-D"):
        merge_cells(np.zeros((2, 2, 2), bool))
    with pytest.raises(ValueError, match="max_cells 0"):
        merge_cells(np.zeros((2, 2), bool), 0)


# ---- map -> boxes ------------------------------------------------------------------------
def test_map_boxes_place_a_block_where_the_map_is_occupied():
    data = np.zeros((20, 30), np.int8)
    data[4:6, 10:13] = 100  # rows 4-5 (y), cols 10-12 (x)
    data[15, 2] = -1  # unknown: no box by default
    omap = OccupancyMap(data, 0.1, origin_x=-1.0, origin_y=2.0)
    boxes = map_boxes(omap, WorldConfig(obstacle_height_m=0.4))
    assert len(boxes) == 1
    b = boxes[0]
    assert b.center == pytest.approx((-1.0 + 1.15, 2.0 + 0.5, 0.2))
    assert b.size == pytest.approx((0.3, 0.2, 0.4))
    with_unknown = map_boxes(omap, WorldConfig(unknown_as_obstacle=True))
    assert len(with_unknown) == 2


def test_map_boxes_respect_region_and_max_size():
    data = np.zeros((10, 100), np.int8)
    data[5, :] = 100  # a 5 m wall at 0.05 m/cell
    omap = OccupancyMap(data, 0.05)
    boxes = map_boxes(omap, WorldConfig(max_box_m=1.0))
    assert len(boxes) == 5 and all(b.size[0] == pytest.approx(1.0) for b in boxes)
    inside = map_boxes(omap, WorldConfig(region=(0.0, 0.0, 2.0, 1.0)))
    assert sum(b.size[0] for b in inside) == pytest.approx(2.0)


def test_map_boxes_follow_a_rotated_map_origin():
    data = np.zeros((4, 4), np.int8)
    data[0, 3] = 100  # the cell at map-local x = 0.35, y = 0.05
    omap = OccupancyMap(data, 0.1, origin_x=1.0, origin_y=1.0, origin_yaw=np.pi / 2)
    (b,) = map_boxes(omap)
    assert b.center[:2] == pytest.approx((1.0 - 0.05, 1.0 + 0.35))
    assert b.yaw == pytest.approx(np.pi / 2)


def test_world_config_validation():
    with pytest.raises(ValueError, match="obstacle_height_m = -1"):
        WorldConfig(obstacle_height_m=-1)
    with pytest.raises(ValueError, match="occupied_threshold 120"):
        WorldConfig(occupied_threshold=120)
    with pytest.raises(ValueError, match="region"):
        WorldConfig(region=(1.0, 0.0, 0.0, 1.0))


# ---- textures and meshes -------------------------------------------------------------------
def test_procedural_texture_is_seamless_textured_and_repeatable():
    a = procedural_texture(np.random.default_rng(1), 128)
    b = procedural_texture(np.random.default_rng(1), 128)
    assert a.shape == (128, 128, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    g = a.astype(float).mean(axis=2)
    inner = np.abs(np.diff(g, axis=1)).mean()
    seam = np.abs(g[:, 0] - g[:, -1]).mean()  # wrapping around costs no more than a step
    assert seam < 2 * inner
    assert g.std() > 20  # enough contrast for block matching
    # texture at the scales a matcher's window sees: 8x8 blocks differ from each other
    blocks = g[:64, :64].reshape(8, 8, 8, 8).mean(axis=(1, 3))
    assert blocks.std() > 5


def test_texture_bad_input():
    with pytest.raises(ValueError, match="texture size 4"):
        procedural_texture(np.random.default_rng(0), 4)
    with pytest.raises(ValueError, match="cutoff"):
        procedural_texture(np.random.default_rng(0), 64, cutoff=0.0)
    assert checker_texture(64, 4).shape == (64, 64, 3)


def test_box_mesh_tiles_the_texture_by_metres():
    mesh = box_mesh((2.0, 0.5, 0.25), tile_m=0.5)
    v = np.array(mesh.vertices)
    assert v.shape == (24, 3) and len(mesh.indices) == 36
    assert v.min(axis=0) == pytest.approx([-1.0, -0.25, -0.125])
    uv = np.array(mesh.uvs)
    assert uv.max() == pytest.approx(4.0)  # 2 m / 0.5 m per repeat
    # every triangle faces outwards (counter-clockwise seen from outside)
    n = np.array(mesh.normals)
    for t in np.array(mesh.indices).reshape(-1, 3):
        a, b, c = v[t]
        assert np.dot(np.cross(b - a, c - a), n[t[0]]) > 0


# ---- in PyBullet ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sim_with_map():
    from ntuhr_description.sim import Simulation

    data = np.zeros((40, 40), np.int8)
    data[0, :] = 100
    data[:, 0] = 100
    data[20:24, 25:30] = 100
    data[30:33, 5:8] = 100
    omap = OccupancyMap(data, 0.05, origin_x=-1.0, origin_y=-1.0)
    with Simulation() as sim:
        boxes = sim.build_world(omap, WorldConfig(obstacle_height_m=0.3),
                                np.random.default_rng(2))
        yield sim, omap, boxes


def test_world_from_map_has_boxes_where_the_map_is_occupied(sim_with_map):
    sim, omap, boxes = sim_with_map
    assert 0 < len(boxes) < 10
    rows, cols = np.mgrid[0:omap.height, 0:omap.width]
    xs = omap.origin_x + (cols.ravel() + 0.5) * omap.resolution
    ys = omap.origin_y + (rows.ravel() + 0.5) * omap.resolution
    far = (np.hypot(xs, ys) > 0.2)  # leave out the robot standing at the origin
    xs, ys = xs[far], ys[far]
    occ = (omap.data.ravel() >= 50)[far]
    hits = sim.pb.rayTestBatch(
        [[x, y, 1.0] for x, y in zip(xs, ys, strict=True)],
        [[x, y, -0.1] for x, y in zip(xs, ys, strict=True)],
        physicsClientId=sim.client,
    )
    z = np.array([h[3][2] for h in hits])
    body = np.array([h[0] for h in hits])
    assert np.allclose(z[occ], 0.3, atol=1e-4)  # the top of an obstacle box
    assert np.allclose(z[~occ], 0.0, atol=1e-4)  # the floor
    assert np.all(body[~occ] == sim.floor)
    assert not np.any(np.isin(body[occ], [sim.floor, sim.robot]))


def test_billboard_shows_the_image_upright_and_unmirrored(tmp_path):
    from ntuhr_description.sim import Simulation

    img = np.zeros((64, 64, 3), np.uint8)
    img[:32, :32] = (255, 0, 0)  # top left red
    img[:32, 32:] = (0, 255, 0)  # top right green
    img[32:, :32] = (0, 0, 255)  # bottom left blue
    img[32:, 32:] = (255, 255, 255)
    import cv2

    path = tmp_path / "quadrants.png"
    cv2.imwrite(str(path), img[..., ::-1])  # files are BGR
    with Simulation() as sim:
        q = sim.model.standing_posture(0.0, neck_pitch_rad=0.0)
        sim.reset_pose(q=q)
        cam = sim.camera_poses()[0][:3, 3]
        # 0.5 m in front of the left camera, facing back at the robot (yaw = pi)
        sim.add_billboard(path, cam[0] + 0.5, cam[1], cam[2], np.pi, width_m=0.2)
        left, _ = sim.render_stereo()
        with pytest.raises(SimulationError, match="cannot read image"):
            sim.add_billboard(tmp_path / "missing.png", 1, 0, 0.3, 0, 0.1)
    # the panel covers +-0.1 m at 0.5 m: +-55 px around the image centre
    def colour(r, c):
        return left[r - 3:r + 3, c - 3:c + 3].reshape(-1, 3).mean(axis=0)

    tl, tr = colour(119 - 25, 159 - 25), colour(119 - 25, 159 + 25)
    bl, br = colour(119 + 25, 159 - 25), colour(119 + 25, 159 + 25)
    assert tl.argmax() == 0 and tl[0] > 2 * tl[1:].max()
    assert tr.argmax() == 1 and tr[1] > 2 * tr[[0, 2]].max()
    assert bl.argmax() == 2 and bl[2] > 2 * bl[:2].max()
    assert br.min() > 150


def _ray_heights(sim, xs, ys):
    hits = sim.pb.rayTestBatch([[x, y, 2.0] for x, y in zip(xs, ys, strict=True)],
                               [[x, y, -0.1] for x, y in zip(xs, ys, strict=True)],
                               physicsClientId=sim.client)
    return np.array([h[3][2] for h in hits])


def test_world_from_a_map_file(tmp_path):
    """A Moving AI map file (row 0 at the top) becomes boxes on its '@' cells."""
    from ntuhr_description.sim import Simulation

    rows = ["@@@@@@@@@@",
            "@........@",
            "@..@@....@",
            "@........@",
            "@@@@@@@@@@"]
    path = tmp_path / "room.map"
    path.write_text("type octile\nheight 5\nwidth 10\nmap\n" + "\n".join(rows) + "\n")
    with Simulation() as sim:
        sim.reset_pose(-5.0, -5.0, 0.0)  # out of the way
        omap = sim.load_map_file(path, WorldConfig(obstacle_height_m=0.25), resolution=0.2)
        assert omap.data.shape == (5, 10)
        # the '@@' pair of the middle row: file row 2 -> map row 2 (from the bottom), cols 3-4
        z = _ray_heights(sim, [0.7, 0.9, 0.5, 1.1], [0.5, 0.5, 0.5, 0.5])
        assert np.allclose(z, [0.25, 0.25, 0.0, 0.0], atol=1e-4)
        z = _ray_heights(sim, [0.5], [0.1])  # bottom wall
        assert z[0] == pytest.approx(0.25, abs=1e-4)


@pytest.mark.data
def test_world_from_the_depot_map_region():
    """The real depot map (ROS yaml + pgm), limited to a region, read in place."""
    from ntuhr_bringup.datapath import data_dir
    from ntuhr_description.sim import Simulation

    path = data_dir() / "maps" / "ros" / "nav2_depot" / "depot.yaml"
    if not path.exists():
        pytest.skip(f"{path} is missing")
    from ntuhr_common.maps import load_map

    omap = load_map(path)
    # a 6 m x 6 m window around the map centre
    cx = omap.origin_x + omap.width * omap.resolution / 2
    cy = omap.origin_y + omap.height * omap.resolution / 2
    region = (cx - 3, cy - 3, cx + 3, cy + 3)
    with Simulation() as sim:
        sim.reset_pose(cx + 20, cy + 20, 0.0)
        boxes = sim.build_world(omap, WorldConfig(region=region, obstacle_height_m=0.4))
        assert len(boxes) > 0
        rng = np.random.default_rng(0)
        xs = rng.uniform(region[0] + 0.05, region[2] - 0.05, 400)
        ys = rng.uniform(region[1] + 0.05, region[3] - 0.05, 400)
        cells = [omap.world_to_cell(x, y) for x, y in zip(xs, ys, strict=True)]
        occ = np.array([omap.data[r, c] >= 50 for r, c in cells])
        z = _ray_heights(sim, xs, ys)
    assert occ.sum() > 10 and (~occ).sum() > 10  # both kinds sampled
    assert np.allclose(z[occ], 0.4, atol=1e-4)
    assert np.allclose(z[~occ], 0.0, atol=1e-4)


def test_many_boxes_share_few_bodies_and_rotated_maps_collide_where_drawn():
    """300 isolated obstacle cells become 300 boxes in a few static bodies (<= 256 each);
    a map with a turned origin puts its boxes (collision and ray hits) where it says."""
    from ntuhr_description.sim import Simulation

    rng = np.random.default_rng(4)
    data = np.zeros((60, 60), np.int8)
    cells = rng.choice(30 * 30, 300, replace=False)
    data[2 * (cells // 30), 2 * (cells % 30)] = 100  # never adjacent: no merging
    yaw = 0.4
    omap = OccupancyMap(data, 0.05, origin_x=2.0, origin_y=-1.0, origin_yaw=yaw)
    with Simulation() as sim:
        sim.reset_pose(-5.0, -5.0, 0.0)
        n0 = len(sim.world.bodies)
        boxes = sim.build_world(omap, WorldConfig(obstacle_height_m=0.2, chunk_m=8.0))
        assert len(boxes) == 300
        assert 2 <= len(sim.world.bodies) - n0 <= 4  # >= 300 / 256; the map spans 2 chunks
        rows, cols = np.nonzero(data >= 50)
        lx, ly = (cols + 0.5) * 0.05, (rows + 0.5) * 0.05  # map-local cell centres
        xs = 2.0 + np.cos(yaw) * lx - np.sin(yaw) * ly
        ys = -1.0 + np.sin(yaw) * lx + np.cos(yaw) * ly
        assert np.allclose(_ray_heights(sim, xs, ys), 0.2, atol=1e-4)
        # between obstacle cells (the free odd cells) the rays reach the floor
        lx2, ly2 = lx + 0.05, ly + 0.05
        xs2 = 2.0 + np.cos(yaw) * lx2 - np.sin(yaw) * ly2
        ys2 = -1.0 + np.sin(yaw) * lx2 + np.cos(yaw) * ly2
        assert np.allclose(_ray_heights(sim, xs2, ys2), 0.0, atol=1e-4)


def test_floor_grows_under_a_map_far_from_the_origin():
    from ntuhr_description.sim import Simulation

    data = np.zeros((20, 20), np.int8)
    data[5:8, 5:8] = 100
    omap = OccupancyMap(data, 0.1, origin_x=40.0, origin_y=30.0)
    with Simulation() as sim:
        sim.build_world(omap, WorldConfig(floor_margin_m=2.0))
        x0, y0, x1, y1 = sim.world.floor_extent
        assert x0 <= -20 and y0 <= -20  # still covers the start area
        assert x1 >= 44.0 and y1 >= 34.0  # map (40..42, 30..32) plus the margin
        # a camera over the far map sees floor texture, not the uniform empty background
        sim.reset_pose(41.0, 31.5, 0.0)
        left, _ = sim.render_stereo()
    assert left[200:].astype(float).mean(axis=2).std() > 10


@pytest.mark.parametrize("yaw", [0.0, 0.25, -0.3])
def test_both_cameras_see_the_textured_floor_at_any_heading(yaw):
    """The collision plane must never show through the textured floor (it z-fights)."""
    from ntuhr_description.sim import Simulation

    with Simulation() as sim:
        sim.build_world(OccupancyMap(np.zeros((10, 10), np.int8), 0.1))
        sim.reset_pose(0.0, 0.0, yaw)
        for img in sim.render_stereo():
            floor = img[180:].astype(float)
            assert floor.std(axis=(0, 1)).mean() > 8, "the floor rendered without its texture"
            assert (floor.max(axis=2) > 250).mean() < 0.05  # no white checker squares
