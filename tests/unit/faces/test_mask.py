import cv2
import numpy as np
import pytest

from ntuhr_faces.errors import BadImage
from ntuhr_faces.mask import FaceMaskConfig, face_box, normalise_crop

pytestmark = pytest.mark.unit


def _face_and_neck():
    p = np.zeros((120, 120), np.uint8)
    cv2.ellipse(p, (60, 50), (20, 26), 0, 0, 360, 230, -1)  # face 40 x 52
    cv2.rectangle(p, (50, 70), (70, 118), 230, -1)  # neck, skin too
    return p


def test_rule_cuts_the_neck_off_and_keeps_the_face():
    p = _face_and_neck()
    x, y, w, h = face_box(p, (30, 15, 60, 105))
    assert abs(x - 40) <= 2 and abs(x + w - 80) <= 2  # the face's columns
    assert abs(y - 24) <= 3  # its top
    assert h <= 1.4 * w + 1  # the neck below max_aspect is cut
    assert y + h < 118


def test_rule_ignores_a_side_blob_smaller_than_the_face():
    p = _face_and_neck()
    p[40:50, 0:8] = 230  # a hand at the window edge
    x, _, w, _ = face_box(p, (0, 15, 100, 105))
    assert x >= 38 and x + w <= 82


def test_empty_window_gives_none():
    assert face_box(np.zeros((50, 50), np.uint8), (10, 10, 20, 20)) is None


def test_normalise_equalises_and_resizes():
    g = np.tile(np.linspace(100, 120, 40).astype(np.uint8), (50, 1))
    c = normalise_crop(g, (5, 5, 30, 40), size=(16, 20))
    assert c.shape == (20, 16)
    assert c.max() - c.min() > 200  # equalisation stretched a 20-level ramp


def test_bad_inputs():
    with pytest.raises(BadImage, match="non-empty"):
        face_box(np.zeros((0, 0), np.uint8), (0, 0, 1, 1))
    with pytest.raises(BadImage, match="outside"):
        normalise_crop(np.zeros((10, 10), np.uint8), (20, 20, 5, 5))
    with pytest.raises(ValueError, match="aspect"):
        FaceMaskConfig(min_aspect=2.0, max_aspect=1.0)
