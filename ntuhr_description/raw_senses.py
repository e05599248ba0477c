"""The few fields the state node reads from its 200 Hz senses, straight from their CDR bytes.

Pure (``struct``, numpy; no rclpy). rclpy turns every message it takes into Python message
objects (an Imu is ~30 nested objects and arrays): at 200 Hz of ``/imu``, 100 Hz of
``/joint_states`` and 2 x 100 Hz of sole wrenches that cost ~6 % of a core on this machine,
more than the estimator itself. The state node therefore subscribes ``raw=True`` and reads
only what it uses, at the fixed offsets the ROS 2 serialisation (plain CDR, XCDR1: a 4-byte
encapsulation header, then every primitive aligned to its size from the body's start) gives
them:

* :func:`imu`: the stamp, ``angular_velocity`` and ``linear_acceleration``;
* :func:`wrench_force_z`: the stamp and ``wrench.force.z``;
* :func:`joint_state`: the stamp, the names (cached by their bytes: the simulation sends the
  same list every time) and the positions.

Truncated or inconsistent bytes raise ``ValueError`` with the reason (the node counts and
drops them). Tests compare every field with rclpy's own deserialisation.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

from ntuhr_description import raw_tf

_NAMES_CACHE: dict[bytes, tuple[str, ...]] = {}


def _body(data: bytes) -> tuple[memoryview, str]:
    """The CDR body and its byte order ('<' or '>') from the encapsulation header."""
    if len(data) < 4:
        raise ValueError(f"{len(data)} bytes: no CDR encapsulation header")
    kind = data[1]
    if data[0] != 0 or kind not in (0, 1):
        raise ValueError(f"CDR encapsulation {bytes(data[:2]).hex()} is not plain CDR")
    return memoryview(data)[4:], "<" if kind == 1 else ">"


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) // n * n


def _header(body: memoryview, order: str) -> tuple[int, int]:
    """(stamp [ns], offset after the header) of a std_msgs/Header at the body's start."""
    try:
        sec, nsec, n = struct.unpack_from(order + "iII", body, 0)
    except struct.error:
        raise ValueError(f"{len(body)} bytes: the header is truncated") from None
    end = 12 + n
    if n == 0 or end > len(body) or body[end - 1] != 0:
        raise ValueError("the header's frame_id is not a terminated string inside the message")
    if nsec >= 1_000_000_000:
        raise ValueError(f"stamp nanosec {nsec} is not below 1e9")
    return sec * 1_000_000_000 + nsec, end


def imu(data: bytes) -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """(stamp [ns], angular velocity (3,), linear acceleration (3,)) of a sensor_msgs/Imu."""
    body, order = _body(data)
    ns, off = _header(body, order)
    off = _align(off, 8) + 8 * (4 + 9)  # orientation, its covariance
    try:
        w = struct.unpack_from(order + "3d", body, off)
        a = struct.unpack_from(order + "3d", body, off + 8 * (3 + 9))
    except struct.error:
        raise ValueError(f"{len(body)} bytes: the Imu is truncated") from None
    return ns, w, a


def wrench_force_z(data: bytes) -> tuple[int, float]:
    """(stamp [ns], wrench.force.z) of a geometry_msgs/WrenchStamped."""
    body, order = _body(data)
    ns, off = _header(body, order)
    try:
        (fz,) = struct.unpack_from(order + "d", body, _align(off, 8) + 16)
    except struct.error:
        raise ValueError(f"{len(body)} bytes: the WrenchStamped is truncated") from None
    return ns, fz


def joint_state(data: bytes, max_joints: int = 1000) -> tuple[int, tuple[str, ...], np.ndarray]:
    """(stamp [ns], names, positions (n,)) of a sensor_msgs/JointState (at most ``max_joints``)."""
    body, order = _body(data)
    ns, off = _header(body, order)
    try:
        off = _align(off, 4)
        start = off
        (count,) = struct.unpack_from(order + "I", body, off)
        if count > max_joints:
            raise ValueError(f"{count} joint names, more than {max_joints}")
        off += 4
        for _ in range(count):
            off = _align(off, 4)
            (n,) = struct.unpack_from(order + "I", body, off)
            off += 4 + n
        if off > len(body):
            raise struct.error
        key = bytes(body[start:off])
        names = _NAMES_CACHE.get(key)
        if names is None:
            names = _decode_names(body, order, start, count)
            if len(_NAMES_CACHE) >= 16:
                _NAMES_CACHE.clear()
            _NAMES_CACHE[key] = names
        off = _align(off, 4)
        (npos,) = struct.unpack_from(order + "I", body, off)
        if npos > max_joints:
            raise ValueError(f"{npos} joint positions, more than {max_joints}")
        off = _align(off + 4, 8) if npos else off + 4
        if off + 8 * npos > len(body):
            raise struct.error
        pos = np.frombuffer(body, dtype=np.dtype(np.float64).newbyteorder(order), count=npos, offset=off)
    except struct.error:
        raise ValueError(f"{len(body)} bytes: the JointState is truncated") from None
    return ns, names, pos.astype(np.float64)


def _decode_names(body: memoryview, order: str, off: int, count: int) -> tuple[str, ...]:
    off += 4
    names = []
    for _ in range(count):
        off = _align(off, 4)
        (n,) = struct.unpack_from(order + "I", body, off)
        raw = bytes(body[off + 4:off + 4 + n])
        if n == 0 or raw[-1] != 0:
            raise ValueError("a joint name is not a terminated string")
        try:
            names.append(raw[:-1].decode())
        except UnicodeDecodeError:
            raise ValueError("a joint name is not UTF-8") from None
        off += 4 + n
    return tuple(names)


# ---- the other way: the simulation's senses as bytes, their layout built once ----------------
# rclpy's publish of a message object converts every field into C (an Imu: ~10 us here, a
# JointState of 24 joints ~20 us, plus building the object in Python): the simulation's
# publisher thread does that ~500 times a simulated second, beside the physics. These lay out
# the plain CDR (XCDR1, little endian) once and write only the stamp and the numbers.


def _diagonal3(v: float) -> list[float]:
    """A 3x3 row-major covariance with ``v`` on its diagonal."""
    return [float(v), 0.0, 0.0, 0.0, float(v), 0.0, 0.0, 0.0, float(v)]


class ImuBytes:
    """A sensor_msgs/Imu without orientation (``orientation_covariance[0] = -1``, as
    :func:`ntuhr_bringup.conversions.imu_to_msg` builds it) in ``frame_id``, one variance per
    axis of each rate; :meth:`pack` fills in the stamp and the two vectors."""

    def __init__(self, frame_id: str, *, angular_velocity_variance: float = 0.0,
                 linear_acceleration_variance: float = 0.0) -> None:
        buf = raw_tf._header(frame_id)
        raw_tf._align(buf, 8)
        buf.extend(struct.pack("<4d", 0.0, 0.0, 0.0, 1.0))  # orientation: not provided
        buf.extend(struct.pack("<9d", -1.0, *([0.0] * 8)))
        self._w_at = len(buf)
        buf.extend(struct.pack("<12d", 0.0, 0.0, 0.0, *_diagonal3(angular_velocity_variance)))
        self._a_at = len(buf)
        buf.extend(struct.pack("<12d", 0.0, 0.0, 0.0, *_diagonal3(linear_acceleration_variance)))
        self._template = bytes(buf)

    def pack(self, stamp_ns: int, angular_velocity: Sequence[float], linear_acceleration: Sequence[float]) -> bytes:
        """The sample at ``stamp_ns``: angular velocity (3,) [rad/s], specific force (3,) [m/s^2]."""
        buf = raw_tf._stamped(self._template, stamp_ns)
        struct.pack_into("<3d", buf, self._w_at, *angular_velocity)
        struct.pack_into("<3d", buf, self._a_at, *linear_acceleration)
        return bytes(buf)


class WrenchBytes:
    """A geometry_msgs/WrenchStamped in ``frame_id``; :meth:`pack` fills in the stamp, the
    force [N] and the torque [N m]."""

    def __init__(self, frame_id: str) -> None:
        buf = raw_tf._header(frame_id)
        raw_tf._align(buf, 8)
        self._at = len(buf)
        buf.extend(b"\x00" * 48)
        self._template = bytes(buf)

    def pack(self, stamp_ns: int, force: Sequence[float], torque: Sequence[float]) -> bytes:
        buf = raw_tf._stamped(self._template, stamp_ns)
        struct.pack_into("<6d", buf, self._at, *force, *torque)
        return bytes(buf)


class JointStateBytes:
    """A sensor_msgs/JointState of the joints ``names`` (empty frame_id, as the simulation
    sends it) with a position, a velocity and an effort for each; :meth:`pack` fills them in."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(str(n) for n in names)
        n = len(self.names)
        buf = raw_tf._header("")
        raw_tf._align(buf, 4)
        buf.extend(struct.pack("<I", n))
        for name in self.names:
            raw_tf._string(buf, name)
        self._at = []
        for _ in range(3):  # position, velocity, effort
            raw_tf._align(buf, 4)
            buf.extend(struct.pack("<I", n))
            if n:
                raw_tf._align(buf, 8)
            self._at.append(len(buf))
            buf.extend(b"\x00" * (8 * n))
        self._template = bytes(buf)

    def pack(self, stamp_ns: int, position: np.ndarray, velocity: np.ndarray, effort: np.ndarray) -> bytes:
        """The sample at ``stamp_ns``: (n,) positions [rad], velocities [rad/s], efforts [N m]."""
        n = len(self.names)
        buf = raw_tf._stamped(self._template, stamp_ns)
        for at, values, what in zip(self._at, (position, velocity, effort), ("positions", "velocities", "efforts"),
                                    strict=True):
            arr = np.asarray(values, dtype="<f8")
            if arr.shape != (n,):
                raise ValueError(f"{arr.shape[0] if arr.ndim == 1 else arr.shape} {what} for {n} joints")
            buf[at:at + 8 * n] = arr.tobytes()
        return bytes(buf)
