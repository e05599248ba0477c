"""Angles and rotations: the one angle wrap, quaternion <-> matrix, yaw <-> quaternion.

Quaternions are (x, y, z, w) tuples, the order of ``geometry_msgs/Quaternion`` and of
PyBullet; the message versions in the nodes' conversions call these. Conventions (REP 103):
yaw is counter-clockwise about +z [rad].
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Quaternion = tuple[float, float, float, float]  # (x, y, z, w)


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle [rad], or an array of them, to [-pi, pi).

    A float gives a float, an array an array of the same shape; a list or tuple is read as
    an array.
    """
    if isinstance(a, (list, tuple)):
        a = np.asarray(a, dtype=float)
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def quaternion_to_matrix(q: Sequence[float]) -> np.ndarray:
    """(3, 3) rotation of a unit quaternion (x, y, z, w); the quaternion is not normalised."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(R: np.ndarray) -> Quaternion:
    """Unit quaternion (x, y, z, w) of a (3, 3) rotation (Shepperd's branch on the largest
    diagonal term, so no division by a small number)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x, y, z = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        w, x, y, z = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        w, x, y, z = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        w, x, y, z = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    return (float(x), float(y), float(z), float(w))


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """Quaternion (x, y, z, w) of a rotation by ``yaw`` [rad] about +z."""
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def quaternion_to_yaw(q: Sequence[float]) -> float:
    """Heading [rad] of a quaternion (x, y, z, w): the rotation's projection on the z axis.

    The quaternion is normalised first. Raises ``ValueError`` if it is not finite or has zero
    length.
    """
    vals = tuple(float(v) for v in q)
    if len(vals) != 4:
        raise ValueError(f"orientation {vals} is not an (x, y, z, w) quaternion")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"orientation {vals} is not finite")
    norm = math.sqrt(sum(v * v for v in vals))
    if norm < 1e-9:
        raise ValueError("orientation quaternion has zero length")
    x, y, z, w = (v / norm for v in vals)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
