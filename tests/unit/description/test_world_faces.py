"""Face billboards of world files: the ``faces:`` list read and checked, and the shipped
default world's faces where the head camera sees them from the start pose, clear of the
first walk (1 m straight ahead). Geometry only: no shared data needed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ntuhr_description.world import FaceBillboard, read_world_faces

pytestmark = pytest.mark.unit

WORLDS = Path(__file__).resolve().parents[3] / "ntuhr_description" / "worlds"
#: the Caltech Faces_easy face region (fractions of the photo: x0, y0, x1, y1) and the
#: photos' height / width range: the part of a billboard that must be in view
FACE_BOX = (0.24, 0.14, 0.76, 0.78)
ASPECTS = (1.1, 1.35)


def _world(tmp_path, faces_text: str) -> Path:
    p = tmp_path / "w.yaml"
    p.write_text("image: w.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n" + faces_text)
    return p


def test_faces_are_read_with_relative_images_beside_the_world(tmp_path):
    w = _world(tmp_path, "faces:\n- {image: a.png, x: 1, y: 2, z: 0.3, yaw: 3.1, width_m: 0.2, name: ann}\n"
                         "- {image: data://faces/b.jpg, x: 0, y: 0, z: 0.2, yaw: 0, width_m: 0.3}\n")
    a, b = read_world_faces(w)
    assert a == FaceBillboard(str(tmp_path / "a.png"), 1.0, 2.0, 0.3, 3.1, 0.2, "ann")
    assert b.image == "data://faces/b.jpg" and b.name == ""
    assert read_world_faces(_world(tmp_path, "")) == ()
    assert read_world_faces(tmp_path / "room.map") == ()  # Moving AI maps hold no faces


@pytest.mark.parametrize("text, message", [
    ("faces: {image: a.png}\n", "faces must be a list"),
    ("faces:\n- [1, 2]\n", r"faces\[0\] must be a mapping"),
    ("faces:\n- {image: a.png, x: 1, y: 0, z: 0.2, yaw: 0}\n", r"missing keys \['width_m'\]"),
    ("faces:\n- {image: a.png, x: 1, y: 0, z: 0.2, yaw: 0, width_m: 0.2, colour: red}\n", r"unknown keys \['colour'\]"),
    ("faces:\n- {image: a.png, x: one, y: 0, z: 0.2, yaw: 0, width_m: 0.2}\n", "must be numbers"),
    ("faces:\n- {image: a.png, x: 1, y: 0, z: 0.2, yaw: 0, width_m: -1}\n", "width_m -1.0 must lie in"),
])
def test_bad_faces_lists_are_rejected_naming_the_entry(tmp_path, text, message):
    with pytest.raises(ValueError, match=message):
        read_world_faces(_world(tmp_path, text))


def _start_camera():
    """The left head camera's world pose (x forward, z up) and K, the robot standing at the origin."""
    from ntuhr_description.sim import Simulation
    from ntuhr_description.walker import SimWalker
    from ntuhr_description.walking import WalkingController

    with Simulation() as sim:
        walker = SimWalker(sim, WalkingController(sim.model))
        for _ in range(40):
            walker.tick()
        return sim.camera_poses()[0], sim.camera_info()


def _project(T: np.ndarray, K: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    c = T[:3, :3].T @ (p - T[:3, 3])  # camera link: x forward, y left, z up
    depth = c[0]
    return K[0, 0] * -c[1] / depth + K[0, 2], K[1, 1] * -c[2] / depth + K[1, 2], depth


def test_the_default_world_faces_are_in_view_from_the_start_and_clear_of_the_first_walk():
    faces = read_world_faces(WORLDS / "default.yaml")
    assert len(faces) >= 2 and all(f.name for f in faces) and len({f.name for f in faces}) == len(faces)
    T, info = _start_camera()
    K = np.asarray(info.K)
    for f in faces:
        # the photo faces the camera (its normal points at the start pose within 10 deg)
        to_cam = math.atan2(T[1, 3] - f.y, T[0, 3] - f.x)
        assert abs(math.remainder(f.yaw - to_cam, 2 * math.pi)) < math.radians(10), f
        across = np.array([-math.sin(f.yaw), math.cos(f.yaw), 0.0])
        for aspect in ASPECTS:
            h = aspect * f.width_m
            top = f.z + h / 2
            assert f.z - h / 2 > -0.03, f"{f.name}: the panel sinks into the floor"
            x0, y0, x1, y1 = FACE_BOX
            for fx in (x0, x1):
                for fy in (y0, y1):
                    p = np.array([f.x, f.y, top - fy * h]) + (fx - 0.5) * f.width_m * across
                    u, v, depth = _project(T, K, p)
                    assert depth > 0.5 and 0 <= u < info.width and 0 <= v < info.height, (f.name, aspect, u, v)
        # both panel edges keep clear of the straight walk to (1, 0) (footprint 0.12 m + margin)
        for s in (-0.5, 0.5):
            ex, ey = f.x + s * f.width_m * across[0], f.y + s * f.width_m * across[1]
            dx = max(0.0 - ex, 0.0, ex - 1.0)
            assert math.hypot(dx, ey) > 0.25, f"{f.name} edge ({ex:.2f}, {ey:.2f}) is near the first walk"


def test_billboards_of_absent_shared_data_are_left_out_and_others_must_exist(tmp_path, monkeypatch):
    import cv2

    from ntuhr_description.errors import SimulationError
    from ntuhr_description.world import load_billboard_images

    data = tmp_path / "data"
    monkeypatch.setenv("NTUHR_DATA", str(data))
    faces = [FaceBillboard("data://faces/p.png", 1, 0, 0.2, math.pi, 0.2),
             FaceBillboard("data://faces/q.png", 1, 0.5, 0.2, math.pi, 0.2)]
    placed, absent = load_billboard_images(faces)
    assert placed == [] and absent == faces  # no shared data: nothing placed, nothing raised
    (data / "faces").mkdir(parents=True)
    bgr = np.zeros((8, 6, 3), np.uint8)
    bgr[..., 2] = 255  # red
    cv2.imwrite(str(data / "faces" / "p.png"), bgr)
    placed, absent = load_billboard_images(faces)
    assert absent == faces[1:] and placed[0][1] == faces[0]
    assert placed[0][0].shape == (8, 6, 3) and np.all(placed[0][0][..., 0] == 255)  # read as RGB
    with pytest.raises(SimulationError, match="cannot read image"):
        load_billboard_images([FaceBillboard(str(tmp_path / "mine.png"), 1, 0, 0.2, 0, 0.2)])
