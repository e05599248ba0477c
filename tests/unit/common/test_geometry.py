"""The one angle wrap and the quaternion helpers of ntuhr_common.geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.geometry import (
    matrix_to_quaternion,
    quaternion_to_matrix,
    quaternion_to_yaw,
    wrap_angle,
    yaw_to_quaternion,
)

pytestmark = pytest.mark.unit


def test_wrap_angle_lands_in_half_open_range_for_floats_and_arrays():
    a = np.linspace(-20.0, 20.0, 4001)
    w = wrap_angle(a)
    assert isinstance(w, np.ndarray) and w.shape == a.shape
    assert np.all(w >= -math.pi) and np.all(w < math.pi)
    assert np.allclose(np.sin(w), np.sin(a)) and np.allclose(np.cos(w), np.cos(a))
    assert isinstance(wrap_angle(3.5), float) and wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle([0.0, 2 * math.pi]) == pytest.approx([0.0, 0.0])


def test_quaternion_matrix_round_trip_on_random_rotations():
    rng = np.random.default_rng(3)
    for q in rng.normal(size=(200, 4)):
        q = q / np.linalg.norm(q)
        R = quaternion_to_matrix(q)
        assert R @ R.T == pytest.approx(np.eye(3), abs=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
        back = np.array(matrix_to_quaternion(R))
        assert min(np.abs(back - q).max(), np.abs(back + q).max()) < 1e-9  # q and -q are one rotation


def test_yaw_quaternion_round_trip_and_rejects_bad_quaternions():
    for yaw in (-3.1, -1.0, 0.0, 0.5, 3.1):
        q = yaw_to_quaternion(yaw)
        assert quaternion_to_yaw(q) == pytest.approx(yaw, abs=1e-12)
        R = quaternion_to_matrix(q)
        assert math.atan2(R[1, 0], R[0, 0]) == pytest.approx(yaw, abs=1e-12)
    assert quaternion_to_yaw((0.0, 0.0, 2.0, 0.0)) == pytest.approx(math.pi)  # normalised first
    with pytest.raises(ValueError, match="not finite"):
        quaternion_to_yaw((0.0, 0.0, float("nan"), 1.0))
    with pytest.raises(ValueError, match="zero length"):
        quaternion_to_yaw((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"\(x, y, z, w\)"):
        quaternion_to_yaw((0.0, 1.0))
