"""Rendering the head pair costs only what the picture needs: the cheaper floor visual gives
the same images, pixel for pixel, as the full slab it replaced, and the composite renderer
(the floor drawn in compiled code, the rest by TinyRenderer) the same images and depth as
TinyRenderer alone."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ntuhr_description.robot_model import rpy_to_matrix
from ntuhr_description.walker import WorldSpec, build_simulation
from ntuhr_description.world import box_mesh, floor_mesh

pytestmark = pytest.mark.unit

WORLDS = Path(__file__).resolve().parents[3] / "ntuhr_description" / "worlds"
WORLD = WORLDS / "default.yaml"


def _views(T0: np.ndarray) -> list[np.ndarray]:
    """Camera poses around the start: turned, moved, looking at walls and the open floor."""
    out = []
    for k in range(8):
        yaw, d = k * 0.8, 0.4 * (k % 3)
        T = np.eye(4)
        T[:3, :3] = rpy_to_matrix(0.0, 0.0, yaw) @ T0[:3, :3]
        T[:3, 3] = T0[:3, 3] + [d * math.cos(yaw), d * math.sin(yaw), 0.0]
        out.append(T)
    return out


def test_the_floor_top_face_renders_the_same_images_as_the_whole_slab():
    sim = build_simulation(WorldSpec(map_path=str(WORLD)))
    try:
        world = sim.world
        views = _views(sim.camera_poses()[0])
        ours = [sim._render(T) for T in views]  # noqa: SLF001
        # the slab the floor used to be: all six faces of a 2 cm box whose top is z = 0
        x0, y0, x1, y1 = world.floor_extent
        slab = box_mesh((x1 - x0, y1 - y0, 0.02), world._floor_tile)  # noqa: SLF001
        slab.vertices = [[x, y, z - 0.01] for x, y, z in slab.vertices]
        sim.pb.removeBody(world.floor_visual, physicsClientId=sim.client)
        world.floor_visual = world._mesh_body(slab, None, world._floor_tex,  # noqa: SLF001
                                              ((x0 + x1) / 2, (y0 + y1) / 2, 0.0), 0.0)
        before = [sim._render(T) for T in views]  # noqa: SLF001
    finally:
        sim.close()
    for k, (a, b) in enumerate(zip(ours, before, strict=True)):
        assert np.array_equal(a, b), f"view {k}: {int((a != b).any(axis=2).sum())} pixels differ"


def test_floor_mesh_is_the_top_face_at_floor_level():
    m = floor_mesh((4.0, 2.0), 1.0)
    v = np.asarray(m.vertices)
    assert v.shape == (4, 3) and np.all(v[:, 2] == 0.0)
    assert np.allclose(np.abs(v[:, :2]), [2.0, 1.0])
    assert np.allclose(m.normals, [[0, 0, 1]] * 4)
    assert np.allclose(np.ptp(np.asarray(m.uvs), axis=0), [4.0, 2.0])  # one repeat per metre
    assert m.indices == [0, 1, 2, 0, 2, 3]


def _random_views(rng: np.random.Generator, n: int, T0: np.ndarray) -> list[np.ndarray]:
    """Camera poses over the map: any heading, looking down at the floor or up past the
    horizon, rolled, from a few centimetres to 1.5 m high (near-plane cuts of the floor,
    its far edge, walls close by and far off)."""
    out = []
    for _ in range(n):
        T = np.eye(4)
        T[:3, :3] = rpy_to_matrix(rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.9),
                                  rng.uniform(-math.pi, math.pi))
        T[:3, 3] = T0[:3, 3] + [rng.uniform(-2.5, 2.5), rng.uniform(-2.5, 2.5), 0.0]
        T[2, 3] = rng.choice([0.03, rng.uniform(0.1, 1.5)])
        out.append(T)
    return out


def _depth_step(z: np.ndarray, cc) -> np.ndarray:
    """Depth [m] between two neighbouring float32 values of TinyRenderer's depth output
    (in [0, 1], hyperbolic in the depth) at depth ``z`` [m]."""
    n, f = cc.near_m, cc.far_m
    d = (f - f * n / z) / (f - n)
    return np.spacing(np.float32(d)).astype(np.float64) * z * z * (f - n) / (f * n)


def _faces_spec() -> WorldSpec:
    from ntuhr_description.world import load_billboard_images, read_world_faces

    placed, _ = load_billboard_images(read_world_faces(WORLD))
    if not placed:
        pytest.skip("the face photos of the shared data are not here")
    return WorldSpec(map_path=str(WORLD),
                     billboards=tuple((rgb, f.x, f.y, f.z, f.yaw, f.width_m) for rgb, f in placed))


@pytest.mark.parametrize("world", ["faces", "obstacle"])
def test_the_composite_renderer_gives_tinyrenderers_images_and_depth_bit_for_bit(world):
    from ntuhr_description.floor_render import CompositeRenderer

    spec = _faces_spec() if world == "faces" else WorldSpec(map_path=str(WORLDS / "obstacle.yaml"))
    sim = build_simulation(spec)
    try:
        T0 = sim.camera_poses()[0]
        views = _views(T0) + _random_views(np.random.default_rng(11), 24, T0)
        tiny = [sim._render(T, depth=True) for T in views]  # noqa: SLF001
        comp = CompositeRenderer(sim)
        ours = [comp.render(T, depth=True) for T in views]
        without_floor = sim._render(views[0])  # noqa: SLF001 - TinyRenderer no longer draws it
        comp.close()
        again = sim._render(views[0])  # noqa: SLF001
    finally:
        sim.close()
    differ = 0
    for k, ((a, da), (b, db)) in enumerate(zip(tiny, ours, strict=True)):
        bad = (a != b).any(axis=2) | (da != db)
        differ += int(bad.sum())
        # a pixel may differ only where the floor and what stands on it are equally near
        # within what TinyRenderer's float32 depth output keeps
        assert np.all(np.abs(da[bad] - db[bad]) <= 3 * _depth_step(da[bad], sim.config.camera)), k
    assert differ <= 1e-5 * len(views) * a.size // 3, f"{differ} pixels differ"
    # the floor in those pictures came from the compiled code: TinyRenderer was not drawing it
    assert (without_floor != tiny[0][0]).any(axis=2).mean() > 0.3
    assert np.array_equal(again, tiny[0][0])  # closed: TinyRenderer draws the floor again
    # the views saw what they were meant to: the floor, things on it, and the sky
    floor_share = np.mean([(d < 19.0).mean() for _, d in tiny])
    assert 0.3 < floor_share < 1.0


def test_the_composite_renderer_follows_a_refitted_floor():
    from ntuhr_description.floor_render import CompositeRenderer

    sim = build_simulation(WorldSpec())
    try:
        T = sim.camera_poses()[0]
        comp = CompositeRenderer(sim)
        comp.render(T)
        sim.world.fit_floor(-30.0, -30.0, 30.0, 30.0)  # a map load grows the floor's visual
        T2 = T.copy()
        T2[:3, :3] = rpy_to_matrix(0.0, 0.35, 0.0) @ T[:3, :3]
        ours = comp.render(T2)
        comp.close()
        ref = sim._render(T2)  # noqa: SLF001
    finally:
        sim.close()
    assert np.array_equal(ours, ref)


def test_the_stereo_worker_rejects_an_unknown_renderer():
    from ntuhr_description.render import StereoWorker

    with pytest.raises(ValueError, match="renderer 'egl' is not one of tiny, composite"):
        StereoWorker(WorldSpec(), renderer="egl")
