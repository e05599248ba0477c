"""The one place where ntuhr turns messages into numpy arrays and dataclasses, and back.

Every node uses these helpers, so each conversion is written and tested once:

* ``sensor_msgs/Image`` <-> ndarray (there is no cv_bridge in the wheels);
* ``nav_msgs/OccupancyGrid`` <-> :class:`~ntuhr_bringup.datatypes.OccupancyMap`;
* ``geometry_msgs/Pose`` / ``PoseStamped`` <-> :class:`~ntuhr_bringup.datatypes.Pose2D`,
  ``nav_msgs/Path``;
* the ``/footsteps`` and ``/faces`` contracts (``visualization_msgs/MarkerArray``);

plus the Jazzy-safe node runner, the QoS profiles of the interface contract and the
``/diagnostics`` helper.
"""

from __future__ import annotations

import array
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from ntuhr_bringup.datatypes import FaceObservation, Footstep, OccupancyMap, Pose2D
from ntuhr_bringup.env import configure_environment

configure_environment()  # before rclpy creates any participant in this process

import rclpy  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion  # noqa: E402
from nav_msgs.msg import OccupancyGrid, Path  # noqa: E402
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.executors import (  # noqa: E402
    Executor,
    ExternalShutdownException,
    MultiThreadedExecutor,
    SingleThreadedExecutor,
)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import (  # noqa: E402
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import ColorRGBA, Header  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

__all__ = [
    "QOS_DEFAULT",
    "QOS_LATCHED",
    "QOS_SENSOR",
    "QOS_RECORD",
    "Diagnostics",
    "ImageConversionError",
    "MessageError",
    "array_to_image",
    "faces_to_markers",
    "footsteps_to_markers",
    "image_to_array",
    "map_to_occupancy_grid",
    "markers_to_faces",
    "markers_to_footsteps",
    "ns_to_stamp",
    "occupancy_grid_to_map",
    "path_to_poses",
    "pose2d_to_pose",
    "pose2d_to_pose_stamped",
    "pose_to_pose2d",
    "poses_to_path",
    "quaternion_to_yaw",
    "make_executor",
    "run_node",
    "stamp_to_ns",
    "yaw_to_quaternion",
]

# --------------------------------------------------------------------------------------
# QoS of the interface contract
# --------------------------------------------------------------------------------------

#: /map, /robot_description: late subscribers get the last message.
QOS_LATCHED = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: Images, depth, points, joint states. Reliable publishers serve both reliable and
#: best-effort subscribers (the reverse matches nothing).
QOS_SENSOR = QoSProfile(
    depth=5,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
QOS_DEFAULT = QoSProfile(
    depth=10,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: /tf (tf2_ros's depth) and the robot's senses (/imu, /joint_states, the sole wrenches, at
#: 100-200 Hz): deep enough that a reader busy for half a second loses nothing.
QOS_STREAM = QoSProfile(
    depth=100,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: A recorder loses nothing (measured: reliable KEEP_ALL lost nothing at 1 kHz).
QOS_RECORD = QoSProfile(
    depth=1000,
    history=HistoryPolicy.KEEP_ALL,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


class MessageError(ValueError):
    """A message that cannot be converted: the text says which field and why."""


class ImageConversionError(MessageError):
    """A ``sensor_msgs/Image`` that does not describe a valid array, or an unsupported one."""


# --------------------------------------------------------------------------------------
# Time
# --------------------------------------------------------------------------------------


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    if ns < 0:
        raise ValueError(f"time {ns} ns is negative")
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _header(frame_id: str, stamp: Time | None) -> Header:
    return Header(frame_id=frame_id, stamp=stamp if stamp is not None else Time())


# --------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------

# encoding -> (dtype, channels)
_ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    "rgb8": (np.dtype(np.uint8), 3),
    "bgr8": (np.dtype(np.uint8), 3),
    "rgba8": (np.dtype(np.uint8), 4),
    "bgra8": (np.dtype(np.uint8), 4),
    "mono8": (np.dtype(np.uint8), 1),
    "8UC1": (np.dtype(np.uint8), 1),
    "8UC3": (np.dtype(np.uint8), 3),
    "mono16": (np.dtype(np.uint16), 1),
    "16UC1": (np.dtype(np.uint16), 1),
    "32FC1": (np.dtype(np.float32), 1),
}
SUPPORTED_ENCODINGS = tuple(_ENCODINGS)


def image_to_array(msg: Image) -> np.ndarray:
    """Convert a ``sensor_msgs/Image`` to an array of its own channel order.

    Returns
    -------
    (H, W) or (H, W, C) array of the encoding's dtype, in native byte order. Row padding
    (``step`` larger than a packed row) is removed; big-endian data is swapped. The array
    does not share memory with the message.

    Raises
    ------
    ImageConversionError
        unsupported encoding, zero or inconsistent sizes, or a data length that does not
        match ``step * height``.
    """
    enc = msg.encoding
    if enc not in _ENCODINGS:
        raise ImageConversionError(
            f"unsupported image encoding {enc!r} (supported: {', '.join(SUPPORTED_ENCODINGS)})"
        )
    dtype, channels = _ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise ImageConversionError(f"image is empty ({w}x{h})")
    row_bytes = w * channels * dtype.itemsize
    if step < row_bytes:
        raise ImageConversionError(
            f"image step {step} is smaller than a {enc} row of width {w} ({row_bytes} bytes)"
        )
    if step % dtype.itemsize:
        raise ImageConversionError(f"image step {step} is not a multiple of {dtype.itemsize}")
    data = msg.data
    nbytes = len(data)
    if nbytes != step * h:
        raise ImageConversionError(
            f"image data has {nbytes} bytes, expected step*height = {step}*{h} = {step * h}"
        )
    buf = np.frombuffer(data, dtype=np.uint8)
    rows = buf.reshape(h, step)[:, :row_bytes]
    order = ">" if msg.is_bigendian else "<"
    arr = np.ascontiguousarray(rows).view(dtype.newbyteorder(order)).reshape(h, w, channels)
    arr = arr.astype(dtype, copy=True)  # native order, owned memory
    return arr[:, :, 0] if channels == 1 else arr


def array_to_image(
    arr: np.ndarray,
    encoding: str,
    *,
    stamp: Time | None = None,
    frame_id: str = "",
) -> Image:
    """Build a packed, little-endian ``sensor_msgs/Image`` from an array.

    ``arr`` must have the encoding's dtype and channel count: (H, W) for single-channel
    encodings, (H, W, C) otherwise.
    """
    if encoding not in _ENCODINGS:
        raise ImageConversionError(
            f"unsupported image encoding {encoding!r} (supported: {', '.join(SUPPORTED_ENCODINGS)})"
        )
    dtype, channels = _ENCODINGS[encoding]
    a = np.asarray(arr)
    if a.dtype != dtype:
        raise ImageConversionError(f"{encoding} needs a {dtype} array, got {a.dtype}")
    expected_ndim = 2 if channels == 1 else 3
    if a.ndim == 3 and channels == 1 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim != expected_ndim or (channels > 1 and a.shape[2] != channels):
        raise ImageConversionError(
            f"{encoding} needs shape (H, W{'' if channels == 1 else f', {channels}'}), got {a.shape}"
        )
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ImageConversionError(f"image is empty ({a.shape[1]}x{a.shape[0]})")
    a = np.ascontiguousarray(a.astype(dtype.newbyteorder("<"), copy=False))
    msg = Image()
    msg.header = _header(frame_id, stamp)
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = int(a.shape[1] * channels * dtype.itemsize)
    data = array.array("B")
    data.frombytes(a.reshape(-1).view(np.uint8))  # one copy (bytes are copied again, element by element)
    msg.data = data
    return msg


# --------------------------------------------------------------------------------------
# Poses
# --------------------------------------------------------------------------------------


def yaw_to_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))


def quaternion_to_yaw(q: Quaternion) -> float:
    """Heading [rad] of a quaternion (the rotation's projection on the z axis)."""
    vals = (q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in vals):
        raise MessageError(f"orientation {vals} is not finite")
    norm = math.sqrt(sum(v * v for v in vals))
    if norm < 1e-9:
        raise MessageError("orientation quaternion has zero length")
    x, y, z, w = (v / norm for v in vals)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def pose_to_pose2d(pose: Pose) -> Pose2D:
    p = pose.position
    if not all(math.isfinite(v) for v in (p.x, p.y, p.z)):
        raise MessageError(f"position ({p.x}, {p.y}, {p.z}) is not finite")
    return Pose2D(float(p.x), float(p.y), quaternion_to_yaw(pose.orientation))


def pose2d_to_pose(p: Pose2D, z: float = 0.0) -> Pose:
    return Pose(
        position=Point(x=float(p.x), y=float(p.y), z=float(z)),
        orientation=yaw_to_quaternion(p.yaw),
    )


def pose2d_to_pose_stamped(p: Pose2D, frame_id: str, stamp: Time | None = None) -> PoseStamped:
    return PoseStamped(header=_header(frame_id, stamp), pose=pose2d_to_pose(p))


def poses_to_path(poses: Iterable[Pose2D], frame_id: str, stamp: Time | None = None) -> Path:
    header = _header(frame_id, stamp)
    return Path(header=header, poses=[PoseStamped(header=header, pose=pose2d_to_pose(p)) for p in poses])


def path_to_poses(msg: Path) -> list[Pose2D]:
    return [pose_to_pose2d(ps.pose) for ps in msg.poses]


# --------------------------------------------------------------------------------------
# Occupancy grids
# --------------------------------------------------------------------------------------


def occupancy_grid_to_map(msg: OccupancyGrid) -> OccupancyMap:
    """Convert a ``nav_msgs/OccupancyGrid``; raises :class:`MessageError` on a bad one."""
    info = msg.info
    w, h = int(info.width), int(info.height)
    if w <= 0 or h <= 0:
        raise MessageError(f"occupancy grid is empty ({w}x{h})")
    if len(msg.data) != w * h:
        raise MessageError(f"occupancy grid has {len(msg.data)} cells, expected {w}x{h} = {w * h}")
    res = float(info.resolution)
    if not (math.isfinite(res) and res > 0):
        raise MessageError(f"occupancy grid resolution {res} is not positive")
    data = np.frombuffer(msg.data, dtype=np.int8).reshape(h, w).copy()
    if np.any((data < -1) | (data > 100)):
        raise MessageError("occupancy grid values must lie in -1..100")
    o = info.origin
    yaw = quaternion_to_yaw(o.orientation)
    try:
        return OccupancyMap(
            data=data,
            resolution=res,
            origin_x=float(o.position.x),
            origin_y=float(o.position.y),
            origin_yaw=yaw,
            frame_id=msg.header.frame_id or "map",
        )
    except ValueError as exc:
        raise MessageError(f"occupancy grid: {exc}") from None


def map_to_occupancy_grid(m: OccupancyMap, *, stamp: Time | None = None) -> OccupancyGrid:
    msg = OccupancyGrid()
    msg.header = _header(m.frame_id, stamp)
    msg.info.map_load_time = stamp if stamp is not None else Time()
    msg.info.resolution = float(m.resolution)
    msg.info.width = m.width
    msg.info.height = m.height
    msg.info.origin = pose2d_to_pose(Pose2D(m.origin_x, m.origin_y, m.origin_yaw))
    msg.data = np.ascontiguousarray(m.data, dtype=np.int8).tobytes()
    return msg


# --------------------------------------------------------------------------------------
# /footsteps: one CUBE marker per footstep, walking order
# --------------------------------------------------------------------------------------

FOOTSTEP_COLORS = {
    "left": ColorRGBA(r=0.15, g=0.45, b=0.95, a=0.85),
    "right": ColorRGBA(r=0.95, g=0.35, b=0.15, a=0.85),
}


def footsteps_to_markers(
    steps: Sequence[Footstep],
    *,
    frame_id: str = "map",
    stamp: Time | None = None,
    sole_size: tuple[float, float, float] = (0.10, 0.06, 0.01),
) -> MarkerArray:
    """The ``/footsteps`` contract.

    A first marker with action ``DELETEALL`` clears the previous plan; then one ``CUBE``
    per footstep in walking order: ``ns`` "left" or "right", ``id`` the step index,
    ``pose`` the sole centre in ``frame_id``, ``scale`` the sole size [m].
    """
    header = _header(frame_id, stamp)
    out = MarkerArray()
    out.markers.append(Marker(header=header, action=Marker.DELETEALL))
    for i, s in enumerate(steps):
        m = Marker(header=header, ns=s.side, id=i, type=Marker.CUBE, action=Marker.ADD)
        m.pose = pose2d_to_pose(Pose2D(s.x, s.y, s.yaw), z=sole_size[2] / 2.0)
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in sole_size)
        m.color = FOOTSTEP_COLORS[s.side]
        out.markers.append(m)
    return out


def markers_to_footsteps(msg: MarkerArray) -> list[Footstep]:
    """Read the ``/footsteps`` contract back, sorted by ``id`` (the step index).

    ``DELETEALL``/``DELETE`` markers are skipped. Raises :class:`MessageError` on a
    marker of another namespace or type, a repeated id, or a non-finite pose.
    """
    steps: dict[int, Footstep] = {}
    for m in msg.markers:
        if m.action in (Marker.DELETEALL, Marker.DELETE):
            continue
        if m.ns not in ("left", "right"):
            raise MessageError(f"footstep marker {m.id} has ns {m.ns!r}, expected 'left' or 'right'")
        if m.type != Marker.CUBE:
            raise MessageError(f"footstep marker {m.id} has type {m.type}, expected CUBE ({Marker.CUBE})")
        if m.id in steps:
            raise MessageError(f"footstep id {m.id} appears twice")
        p = pose_to_pose2d(m.pose)
        steps[m.id] = Footstep(m.ns, p.x, p.y, p.yaw)
    return [steps[k] for k in sorted(steps)]


# --------------------------------------------------------------------------------------
# /faces: one closed LINE_STRIP per face, pixel coordinates in the camera's optical frame
# --------------------------------------------------------------------------------------


def _face_color(track_id: int, confidence: float) -> ColorRGBA:
    hue = (track_id * 0.618034) % 1.0
    r, g, b = (abs(((hue * 6 + k) % 6) - 3) - 1 for k in (0, 4, 2))
    clip = lambda v: float(min(1.0, max(0.0, v)))  # noqa: E731
    return ColorRGBA(r=clip(r), g=clip(g), b=clip(b), a=float(max(0.2, confidence)))


def faces_to_markers(
    faces: Sequence[FaceObservation],
    *,
    frame_id: str,
    stamp: Time | None = None,
) -> MarkerArray:
    """The ``/faces`` contract.

    A ``DELETEALL`` marker, then per face one ``LINE_STRIP`` (``ns`` "faces", ``id`` the
    track id) whose five points close the box in pixel coordinates of the image named by
    ``frame_id`` (x right, y down, z 0), and whose ``text`` is
    ``identity=<name>;view=<view>;confidence=<0..1>`` (identity ``unknown`` when the face is
    not recognised). ``color.a`` is the confidence (at least 0.2, so a face stays visible).
    """
    header = _header(frame_id, stamp)
    out = MarkerArray()
    out.markers.append(Marker(header=header, ns="faces", action=Marker.DELETEALL))
    for f in faces:
        x, y, w, h = (float(v) for v in f.box)
        m = Marker(header=header, ns="faces", id=int(f.track_id), type=Marker.LINE_STRIP)
        m.action = Marker.ADD
        m.pose.orientation.w = 1.0
        m.points = [
            Point(x=x, y=y, z=0.0),
            Point(x=x + w, y=y, z=0.0),
            Point(x=x + w, y=y + h, z=0.0),
            Point(x=x, y=y + h, z=0.0),
            Point(x=x, y=y, z=0.0),
        ]
        m.scale.x = 2.0  # line width [px]
        m.color = _face_color(f.track_id, f.confidence)
        m.text = f"identity={f.identity};view={f.view};confidence={f.confidence:.3f}"
        out.markers.append(m)
    return out


def markers_to_faces(msg: MarkerArray) -> list[FaceObservation]:
    """Read the ``/faces`` contract back (``DELETEALL`` markers skipped)."""
    faces: list[FaceObservation] = []
    for m in msg.markers:
        if m.action in (Marker.DELETEALL, Marker.DELETE):
            continue
        if m.type != Marker.LINE_STRIP or len(m.points) != 5:
            raise MessageError(f"face marker {m.id} is not a closed 5-point LINE_STRIP")
        try:
            fields = dict(kv.split("=", 1) for kv in m.text.split(";"))
            confidence = float(fields["confidence"])
            identity, view = fields["identity"], fields["view"]
        except (ValueError, KeyError):
            raise MessageError(f"face marker {m.id} has malformed text {m.text!r}") from None
        xs = [p.x for p in m.points[:4]]
        ys = [p.y for p in m.points[:4]]
        x0, y0 = min(xs), min(ys)
        box = (round(x0), round(y0), round(max(xs) - x0), round(max(ys) - y0))
        faces.append(FaceObservation(int(m.id), box, identity, confidence, view))
    return faces


# --------------------------------------------------------------------------------------
# /diagnostics
# --------------------------------------------------------------------------------------

_LEVELS = {
    "ok": DiagnosticStatus.OK,
    "warn": DiagnosticStatus.WARN,
    "error": DiagnosticStatus.ERROR,
    "stale": DiagnosticStatus.STALE,
}


_PID = os.getpid()


class Diagnostics:
    """The node's status on ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``).

    The status is published at once when it is set and again every ``period_s``, with
    the named counters (``count``) and the latest values among its key/values. Thread-safe:
    workers set it too.
    """

    def __init__(
        self,
        node: Node,
        name: str | None = None,
        *,
        hardware_id: str = "ntuhr",
        period_s: float = 1.0,
    ) -> None:
        self._node = node
        self._name = name or f"{node.get_name()}"
        self._hardware_id = hardware_id
        self._lock = threading.Lock()
        self._level = DiagnosticStatus.OK
        self._message = "starting"
        self._values: dict[str, str] = {}
        self._counters: dict[str, int] = {}
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", QOS_DEFAULT)
        # A steady clock: with use_sim_time and no /clock yet (or a paused simulation) the
        # node's own clock stands still, and its status must still be heard.
        self._timer = (
            node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))
            if period_s > 0
            else None
        )

    @property
    def level(self) -> int:
        return int.from_bytes(self._level, "little") if isinstance(self._level, bytes) else int(self._level)

    @property
    def message(self) -> str:
        return self._message

    def counter(self, key: str) -> int:
        with self._lock:
            return self._counters.get(key, 0)

    def value(self, key: str) -> str | None:
        """The latest value published under ``key`` (None: never set)."""
        with self._lock:
            return self._values.get(key)

    def ok(self, message: str, **values: Any) -> None:
        self.set("ok", message, **values)

    def warn(self, message: str, **values: Any) -> None:
        self.set("warn", message, **values)

    def error(self, message: str, **values: Any) -> None:
        self.set("error", message, **values)

    def set(self, level: str, message: str, **values: Any) -> None:
        with self._lock:
            self._level = _LEVELS[level]
            self._message = message
            self._values.update({k: str(v) for k, v in values.items()})
        self.publish()

    def count(self, key: str, n: int = 1) -> int:
        with self._lock:
            self._counters[key] = self._counters.get(key, 0) + n
            return self._counters[key]

    def publish(self) -> None:
        with self._lock:
            # the pid lets bringup tell a restarted node from the stale graph entry of a dead one
            values = {**self._values, **{k: str(v) for k, v in self._counters.items()}, "pid": str(_PID)}
            status = DiagnosticStatus(
                level=self._level,
                name=self._name,
                message=self._message,
                hardware_id=self._hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in sorted(values.items())],
            )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        try:
            self._pub.publish(msg)
        except Exception:  # context shut down while a worker reports: nothing to tell
            pass


# --------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------


def float_range(lo: float, hi: float) -> list[FloatingPointRange]:
    """``ParameterDescriptor.floating_point_range`` for [lo, hi]."""
    return [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]


def int_range(lo: int, hi: int) -> list[IntegerRange]:
    """``ParameterDescriptor.integer_range`` for [lo, hi] in steps of 1."""
    return [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]


def declare_parameters(node: Node, table: dict[str, tuple[Any, str, dict]]) -> dict[str, Any]:
    """Declare a node's parameters from its table {name: (default, description, descriptor
    extras such as ``read_only`` or ``floating_point_range``)}; returns {name: value}, the
    values the node was started with (overrides and parameter files applied)."""
    for name, (default, text, extra) in table.items():
        node.declare_parameter(name, default, ParameterDescriptor(description=text, **extra))
    return {name: node.get_parameter(name).value for name in table}


# --------------------------------------------------------------------------------------
# Node runner
# --------------------------------------------------------------------------------------


def _interrupt_until(ros_up: threading.Event) -> None:
    """Python's SIGINT handler in a node process: a ``KeyboardInterrupt`` until rclpy is up.

    Afterwards rclpy's own handler (installed by ``rclpy.init``, it calls this one) shuts the
    context down, which ends the spin, as it does for SIGTERM. A ``KeyboardInterrupt`` on top
    would be raised wherever the main thread happens to be when Python gets to it: in the
    clean-up, even inside the ``signal.signal`` call that ignores further signals, and the
    process then dies by SIGINT (-2) instead of exiting 0.
    """
    if not ros_up.is_set():
        raise KeyboardInterrupt


#: names the executor every node of this runner spins in (see :func:`executor_kind`)
EXECUTOR_VAR = "NTUHR_EXECUTOR"
EXECUTORS = ("single", "events", "multi")


def executor_kind(kind: str | None = None) -> str:
    """The executor a node spins in: ``kind``, else ``$NTUHR_EXECUTOR``, else ``single``.

    ``single``: rclpy's SingleThreadedExecutor. Callbacks run one at a time in the spinning
    thread; every ntuhr node keeps its callbacks short and does its heavy work (physics,
    matching, face tracking, planning) in its own worker thread.
    ``multi``: the MultiThreadedExecutor. In the installed rclpy it busy-yields (ros2/rclpy
    issue 1452, fixed upstream by PR 1547): while a submitted callback has not started in its
    pool thread, ``_wait_for_ready_callbacks`` returns it again at once instead of waiting. In
    a node whose worker holds the GIL most of the time (the physics, the matcher) a pool
    thread waits milliseconds for the GIL before it starts, and the spinning thread burned
    40-80 % of a core in the simulation and stereo nodes that way.
    ``events``: ``rclpy.experimental.EventsExecutor`` (single-threaded, C++ event queue).
    """
    value = (kind if kind is not None else os.environ.get(EXECUTOR_VAR, "")).strip().lower() or "single"
    if value not in EXECUTORS:
        raise ValueError(f"executor {value!r} (${EXECUTOR_VAR}) must be one of {', '.join(EXECUTORS)}")
    return value


def make_executor(kind: str | None = None, *, num_threads: int = 2, context: Any = None) -> Executor:
    """A new executor of :func:`executor_kind` (``num_threads`` is for ``multi``)."""
    value = executor_kind(kind)
    if value == "multi":
        return MultiThreadedExecutor(num_threads=num_threads, context=context)
    if value == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def run_node(
    node_factory: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    num_threads: int = 2,
    executor_name: str | None = None,
) -> int:
    """The Jazzy-safe main: init, build the node, spin, and always clean up.

    The node spins in :func:`make_executor` (``executor_name``, default ``$NTUHR_EXECUTOR``
    or ``single``). SIGINT and SIGTERM end the spin (``KeyboardInterrupt`` /
    ``ExternalShutdownException``) and the process exits 0. A node that fails to build (bad
    parameters) exits 2 with the reason on stderr.
    """
    configure_environment()
    try:
        kind = executor_kind(executor_name)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    ros_up = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, lambda *_: _interrupt_until(ros_up))
    rclpy.init(args=list(args) if args is not None else sys.argv)
    ros_up.set()
    node: Node | None = None
    executor = make_executor(kind, num_threads=num_threads)
    code = 0
    from rclpy.exceptions import ParameterException  # a value outside its declared range, ...

    try:
        try:
            node = node_factory()
        except (ValueError, TypeError, FileNotFoundError, ParameterException) as exc:
            if not rclpy.ok():
                return 0  # a stop signal came while the node was being built
            print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)  # one line
            return 2
        except Exception:
            if not rclpy.ok():
                return 0  # the signal handler shut the context down under the constructor
            raise
        executor.add_node(node)
        try:
            executor.spin()
        except _rclpy.RCLError:
            # SIGTERM: rclpy's handler shut the context down while the SingleThreadedExecutor
            # was building its wait set ("the given context is not valid"): a clean stop
            if rclpy.ok():
                raise
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # One signal stops the node; a second one (or the KeyboardInterrupt that Python
        # still owes for the first) must not cut the clean-up short.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)
        try:
            executor.shutdown(timeout_sec=2.0)
            if node is not None:
                shutdown = getattr(node, "shutdown", None)
                if callable(shutdown):
                    shutdown()
                node.destroy_node()
        except KeyboardInterrupt:
            pass
        rclpy.try_shutdown()
    return code
