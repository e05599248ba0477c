import cv2
import numpy as np
import pytest

from ntuhr_faces.camshift import MultiCamShift, iou
from ntuhr_faces.errors import BadImage
from ntuhr_faces.head import HeadModel, HeadSearchConfig

pytestmark = pytest.mark.unit


def scene(cx, cy, rng, face=True):
    """A textured background with a head: dark hair ellipse, optionally a skin face in it."""
    img = cv2.resize(rng.integers(60, 200, (12, 16, 3)).astype(np.uint8), (128, 96), interpolation=cv2.INTER_NEAREST)
    cv2.ellipse(img, (cx, cy), (14, 18), 0, 0, 360, (30, 30, 40), -1)
    if face:
        cv2.ellipse(img, (cx, cy + 3), (10, 13), 0, 0, 360, (120, 140, 190), -1)
    return img


def test_refine_moves_to_the_head():
    rng = np.random.default_rng(0)
    f0 = scene(60, 50, np.random.default_rng(5))
    head = HeadModel.learn(f0, (46, 32, 28, 36))
    f1 = scene(65, 47, np.random.default_rng(5))
    cx, cy, a, b, sim = head.refine(f1, 60, 50, 14, 18)
    assert abs(cx - 65) <= 1.5 and abs(cy - 47) <= 1.5
    assert 11 <= a <= 17 and 14 <= b <= 22
    assert sim > 0.5
    del rng


def test_head_member_keeps_the_back_of_the_head():
    """Skin vanishes (the head turns); the head model keeps the track on the hair."""
    bg = np.random.default_rng(7)
    frames = [scene(40 + 2 * t, 50, np.random.default_rng(7), face=t < 8) for t in range(16)]
    mc = MultiCamShift()
    tid = mc.add((26, 32, 28, 36), HeadModel.learn(frames[0], (26, 32, 28, 36)))
    skin = np.zeros((96, 128), np.uint8)
    for t, f in enumerate(frames[1:], 1):
        tracks = mc.step(skin, detect=False, frame=f)
        assert [tr.track_id for tr in tracks] == [tid]
        assert iou(tracks[0].box, (40 + 2 * t - 14, 32, 28, 36)) > 0.5
    del bg


def test_bad_inputs():
    f = scene(60, 50, np.random.default_rng(1))
    with pytest.raises(BadImage, match="too small"):
        HeadModel.learn(f, (0, 0, 1, 1))
    with pytest.raises(BadImage, match="outside"):
        HeadModel.learn(f, (500, 500, 20, 20))
    head = HeadModel.learn(f, (46, 32, 28, 36))
    with pytest.raises(ValueError, match="finite"):
        head.refine(f, np.nan, 50, 14, 18)
    with pytest.raises(ValueError, match="power of two"):
        HeadSearchConfig(bins=7)
    with pytest.raises(ValueError, match="finite counts"):
        HeadModel(np.zeros(512))
