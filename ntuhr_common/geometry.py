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


def matrices_to_quaternions(R: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions (x, y, z, w) of (n, 3, 3) rotations: :func:`matrix_to_quaternion` of each,
    with the same choice of branch (and so of sign)."""
    R = np.asarray(R, dtype=float)
    r00, r11, r22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    tr = r00 + r11 + r22
    out = np.empty((len(R), 4))
    b0 = tr > 0
    b1 = ~b0 & (r00 > r11) & (r00 > r22)
    b2 = ~b0 & ~b1 & (r11 > r22)
    b3 = ~(b0 | b1 | b2)
    d21, d12, d02, d20, d10, d01 = R[:, 2, 1], R[:, 1, 2], R[:, 0, 2], R[:, 2, 0], R[:, 1, 0], R[:, 0, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.sqrt(tr + 1.0) * 2
        out[b0] = np.stack([(d21 - d12) / s, (d02 - d20) / s, (d10 - d01) / s, 0.25 * s], axis=1)[b0]
        s = np.sqrt(1.0 + r00 - r11 - r22) * 2
        out[b1] = np.stack([0.25 * s, (d01 + d10) / s, (d02 + d20) / s, (d21 - d12) / s], axis=1)[b1]
        s = np.sqrt(1.0 + r11 - r00 - r22) * 2
        out[b2] = np.stack([(d01 + d10) / s, 0.25 * s, (d12 + d21) / s, (d02 - d20) / s], axis=1)[b2]
        s = np.sqrt(1.0 + r22 - r00 - r11) * 2
        out[b3] = np.stack([(d02 + d20) / s, (d12 + d21) / s, 0.25 * s, (d10 - d01) / s], axis=1)[b3]
    return out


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
