"""A nav_msgs/Odometry of fixed frames and covariances, serialised by filling in its numbers.

Pure (``struct``; no rclpy), the same way as :mod:`ntuhr_description.raw_tf`. The state node
publishes ``/odom`` 50 times a second; rclpy's publish of an Odometry converts its two
36-number covariances and every field into C each time (a fifth of the state node's CPU in
the bringup, py-spy), while publishing bytes costs ~2 us. :class:`OdometryBytes` lays out the
plain CDR (XCDR1, little endian) once for the frames and covariances, and
:meth:`OdometryBytes.pack` writes the stamp, the pose and the twist at their offsets. Tests
check the bytes against rclpy's own deserialisation.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence

from ntuhr_description.raw_tf import _align, _header, _stamped, _string


class OdometryBytes:
    """The serialised Odometry ``frame_id`` -> ``child_frame_id``; numbers filled in by :meth:`pack`.

    ``pose_variances`` and ``twist_variances``: {index in the 6x6 row-major covariance: value},
    the rest 0 (as :func:`ntuhr_bringup.conversions.odometry_to_msg` takes them).
    """

    def __init__(self, frame_id: str, child_frame_id: str, *, pose_variances: Mapping[int, float] | None = None,
                 twist_variances: Mapping[int, float] | None = None) -> None:
        covariances = []
        for name, given in (("pose_variances", pose_variances), ("twist_variances", twist_variances)):
            cov = [0.0] * 36
            for i, v in (given or {}).items():
                if not 0 <= int(i) < 36:
                    raise ValueError(f"{name}: index {i} is outside the 6x6 covariance")
                if not math.isfinite(float(v)):
                    raise ValueError(f"{name}: value {v} at {i} is not finite")
                cov[int(i)] = float(v)
            covariances.append(cov)
        buf = _header(frame_id)
        _string(buf, child_frame_id)
        _align(buf, 8)
        self._pose_at = len(buf)  # position (3), orientation x y z w (4)
        buf.extend(struct.pack("<7d", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
        buf.extend(struct.pack("<36d", *covariances[0]))
        self._twist_at = len(buf)  # linear (3), angular (3)
        buf.extend(struct.pack("<6d", *([0.0] * 6)))
        buf.extend(struct.pack("<36d", *covariances[1]))
        self._template = bytes(buf)

    def pack(self, stamp_ns: int, position: Sequence[float], orientation_xyzw: Sequence[float],
             twist: Sequence[float]) -> bytes:
        """The message at ``stamp_ns``: ``position`` (3,) [m], ``orientation_xyzw`` (4,), ``twist``
        (6,) linear [m/s] then angular [rad/s] in the child frame."""
        if len(position) != 3 or len(orientation_xyzw) != 4 or len(twist) != 6:
            raise ValueError(f"position, orientation and twist need 3, 4 and 6 numbers, got "
                             f"{len(position)}, {len(orientation_xyzw)} and {len(twist)}")
        buf = _stamped(self._template, stamp_ns)
        struct.pack_into("<7d", buf, self._pose_at, *position, *orientation_xyzw)
        struct.pack_into("<6d", buf, self._twist_at, *twist)
        return bytes(buf)
