"""The one pinhole type and the stereo types built on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.camera import PinholeCamera
from ntuhr_vision.depth import StereoCamera
from ntuhr_vision.errors import CameraInfoError

pytestmark = pytest.mark.unit


def test_intrinsic_matrix_and_field_of_view():
    cam = PinholeCamera(fx=277.13, fy=277.13, cx=159.5, cy=119.5, width=320, height=240)
    assert cam.K == pytest.approx(np.array([[277.13, 0, 159.5], [0, 277.13, 119.5], [0, 0, 1]]))
    assert cam.hfov_deg == pytest.approx(60.0, abs=0.01)  # the NTUHR-II head camera


@pytest.mark.parametrize(("kw", "match"), [
    ({"fx": math.nan}, "camera fx nan is not finite"),
    ({"fy": 0.0}, r"focal lengths \(100.0, 0.0\) px must be positive"),
    ({"width": 0}, "image size 0x8 must be positive"),
])
def test_bad_intrinsics_are_refused(kw, match):
    args = {"fx": 100.0, "fy": 100.0, "cx": 4.5, "cy": 3.5, "width": 10, "height": 8} | kw
    with pytest.raises(ValueError, match=match):
        PinholeCamera(**args)


def test_stereo_camera_is_a_pinhole_camera_with_the_vision_errors():
    cam = StereoCamera()
    assert isinstance(cam, PinholeCamera) and cam.K[0, 0] == cam.fx
    with pytest.raises(CameraInfoError, match="focal lengths"):
        StereoCamera(fx=-1.0)
    with pytest.raises(CameraInfoError, match="baseline 0.0 m"):
        StereoCamera(baseline_m=0.0)
