"""Rendering the head pair costs only what the picture needs: the cheaper floor visual gives
the same images, pixel for pixel, as the full slab it replaced."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.unit
pytest.importorskip("pybullet")

from ntuhr_description.robot_model import rpy_to_matrix  # noqa: E402
from ntuhr_description.walker import WorldSpec, build_simulation  # noqa: E402
from ntuhr_description.world import box_mesh, floor_mesh  # noqa: E402

WORLD = Path(__file__).resolve().parents[3] / "ntuhr_description" / "worlds" / "default.yaml"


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
