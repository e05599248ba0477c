"""Every message <-> plain-type conversion of ntuhr, written and tested once.

Stateless functions, no node and no rclpy runtime (only message classes of the ``*_msgs``
packages), so bags, plots and tests use the same decoders as the nodes:

* stamps: ``builtin_interfaces/Time`` <-> ns;
* ``sensor_msgs/Image`` <-> ndarray (there is no cv_bridge in the wheels), and an image as RGB;
* ``sensor_msgs/CameraInfo`` <-> :class:`~ntuhr_vision.calibration.CameraInfoData` / arrays;
* ``sensor_msgs/PointCloud2`` (x, y, z, rgb) and ``stereo_msgs/DisparityImage``;
* ``geometry_msgs/Pose`` / ``PoseStamped`` <-> :class:`~ntuhr_common.types.Pose2D`,
  ``nav_msgs/Path``, ``nav_msgs/Odometry``, ``geometry_msgs/TransformStamped``;
* ``nav_msgs/OccupancyGrid`` <-> :class:`~ntuhr_common.types.OccupancyMap`;
* the robot's senses: ``sensor_msgs/JointState``, ``sensor_msgs/Imu``,
  ``geometry_msgs/WrenchStamped``;
* the ``/footsteps`` and ``/faces`` contracts (``visualization_msgs/MarkerArray``).

Decoders read fields only, so they also take the messages the ``rosbags`` type store
deserialises. A message that cannot be converted raises :class:`MessageError` (a
``ValueError``) naming the field.
"""

from __future__ import annotations

import array
import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, TransformStamped, WrenchStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from sensor_msgs.msg import CameraInfo, Image, Imu, JointState, PointCloud2, PointField
from std_msgs.msg import ColorRGBA, Header
from stereo_msgs.msg import DisparityImage
from visualization_msgs.msg import Marker, MarkerArray

from ntuhr_common import geometry
from ntuhr_common.types import FaceObservation, Footstep, OccupancyMap, Pose2D

if TYPE_CHECKING:
    from ntuhr_vision.calibration import CameraInfoData

__all__ = [
    "ENCODINGS",
    "SUPPORTED_ENCODINGS",
    "ImageConversionError",
    "MessageError",
    "array_to_image",
    "camera_info_to_data",
    "camera_info_to_msg",
    "cloud_to_points",
    "disparity_to_msg",
    "faces_to_markers",
    "footsteps_to_markers",
    "image_to_array",
    "image_to_rgb",
    "imu_to_arrays",
    "imu_to_msg",
    "joint_state_to_msg",
    "map_to_occupancy_grid",
    "markers_to_faces",
    "markers_to_footsteps",
    "ns_to_stamp",
    "occupancy_grid_to_map",
    "odometry_to_arrays",
    "odometry_to_msg",
    "update_odometry",
    "path_to_poses",
    "points_to_cloud",
    "pose2d_to_pose",
    "pose2d_to_pose_stamped",
    "pose_to_pose2d",
    "poses_to_path",
    "quaternion_to_yaw",
    "seconds_to_stamp",
    "stamp_to_ns",
    "transform_to_msg",
    "wrench_to_msg",
    "yaw_to_quaternion",
]


class MessageError(ValueError):
    """A message that cannot be converted: the text says which field and why."""


class ImageConversionError(MessageError):
    """A ``sensor_msgs/Image`` that does not describe a valid array, or an unsupported one."""


# --------------------------------------------------------------------------------------
# Time
# --------------------------------------------------------------------------------------


def stamp_to_ns(stamp: Time) -> int:
    """``builtin_interfaces/Time`` (or any object with ``sec``, ``nanosec``) -> ns."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    if ns < 0:
        raise ValueError(f"time {ns} ns is negative")
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def seconds_to_stamp(t_s: float) -> Time:
    """A time in seconds, rounded to the nearest nanosecond, as a stamp."""
    return ns_to_stamp(int(round(t_s * 1e9)))


def _header(frame_id: str, stamp: Time | None) -> Header:
    return Header(frame_id=frame_id, stamp=stamp if stamp is not None else Time())


# --------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------

# encoding -> (dtype, channels)
ENCODINGS: dict[str, tuple[np.dtype, int]] = {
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
SUPPORTED_ENCODINGS = tuple(ENCODINGS)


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
    if enc not in ENCODINGS:
        raise ImageConversionError(
            f"unsupported image encoding {enc!r} (supported: {', '.join(SUPPORTED_ENCODINGS)})"
        )
    dtype, channels = ENCODINGS[enc]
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
    if encoding not in ENCODINGS:
        raise ImageConversionError(
            f"unsupported image encoding {encoding!r} (supported: {', '.join(SUPPORTED_ENCODINGS)})"
        )
    dtype, channels = ENCODINGS[encoding]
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


def image_to_rgb(msg: Image) -> np.ndarray:
    """An 8-bit colour or grey image as (H, W, 3) RGB or (H, W) grey uint8.

    bgr8 and bgra8 are reordered, the alpha channel of rgba8 / bgra8 dropped. Raises
    :class:`ImageConversionError` for any other encoding (a depth image, 16-bit mono).
    """
    enc = msg.encoding
    if enc not in ("rgb8", "8UC3", "bgr8", "rgba8", "bgra8", "mono8", "8UC1"):
        raise ImageConversionError(f"image encoding {enc!r} is not a colour or mono8 image")
    arr = image_to_array(msg)
    if enc == "bgr8":
        return np.ascontiguousarray(arr[:, :, ::-1])
    if enc == "rgba8":
        return np.ascontiguousarray(arr[:, :, :3])
    if enc == "bgra8":
        return np.ascontiguousarray(arr[:, :, 2::-1])
    return arr


# --------------------------------------------------------------------------------------
# Cameras: CameraInfo, DisparityImage, PointCloud2
# --------------------------------------------------------------------------------------

_IDENTITY3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def camera_info_to_msg(
    width: int,
    height: int,
    k: np.ndarray,
    p: np.ndarray,
    *,
    d: Sequence[float] = (0.0,) * 5,
    r: np.ndarray | None = None,
    distortion_model: str = "plumb_bob",
    frame_id: str = "",
    stamp: Time | None = None,
) -> CameraInfo:
    """A ``sensor_msgs/CameraInfo``: ``k`` (3, 3) and ``p`` (3, 4) [px], ``d`` the
    distortion coefficients, ``r`` (3, 3) the rectifying rotation (None: identity)."""
    msg = CameraInfo()
    msg.header = _header(frame_id, stamp)
    msg.width, msg.height = int(width), int(height)
    msg.distortion_model = distortion_model
    msg.d = [float(v) for v in d]
    msg.k = [float(v) for v in np.asarray(k, float).ravel()]
    msg.r = list(_IDENTITY3) if r is None else [float(v) for v in np.asarray(r, float).ravel()]
    msg.p = [float(v) for v in np.asarray(p, float).ravel()]
    return msg


def camera_info_to_data(msg: CameraInfo, *, max_pixels: int = 100_000_000) -> CameraInfoData:
    """``sensor_msgs/CameraInfo`` -> :class:`~ntuhr_vision.calibration.CameraInfoData`.

    Every field is checked first (:func:`ntuhr_bringup.validate.camera_intrinsics`); an
    all-zero R means none (identity), a P without focal length means K's. Raises
    :class:`MessageError` naming the camera's frame and the field.
    """
    from ntuhr_bringup.validate import camera_intrinsics  # validate imports this module
    from ntuhr_vision.calibration import CameraInfoData

    frame = msg.header.frame_id or "?"
    try:
        camera_intrinsics(msg, max_pixels=max_pixels)
    except ValueError as exc:
        raise MessageError(f"camera_info for {frame}: {exc}") from None
    k = np.asarray(msg.k, float).reshape(3, 3)
    if k[0, 0] <= 0:
        raise MessageError(f"camera_info for {frame} is uncalibrated (K[0] = 0)")
    p = np.asarray(msg.p, float).reshape(3, 4)
    r = np.asarray(msg.r, float).reshape(3, 3)
    return CameraInfoData(int(msg.width), int(msg.height), k, d=np.asarray(msg.d, float),
                          r=r if np.any(r) else np.eye(3), p=p if p[0, 0] > 0 else None,
                          distortion_model=msg.distortion_model or "plumb_bob")


def disparity_to_msg(
    disparity: np.ndarray,
    *,
    focal_px: float,
    baseline_m: float,
    min_disparity: float,
    max_disparity: float,
    frame_id: str = "",
    stamp: Time | None = None,
) -> DisparityImage:
    """A ``stereo_msgs/DisparityImage`` of a (H, W) disparity [px]: non-finite pixels are
    written as ``min_disparity - 1`` (the message's "invalid"); the valid window leaves out
    the left ``max_disparity`` columns, which no disparity of the range can reach."""
    d = np.asarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise ImageConversionError(f"disparity must be (H, W), got {d.shape}")
    h, w = d.shape
    invalid = np.float32(min_disparity - 1.0)
    msg = DisparityImage()
    msg.header = _header(frame_id, stamp)
    msg.image = array_to_image(np.where(np.isfinite(d), d, invalid).astype(np.float32), "32FC1",
                               stamp=stamp, frame_id=frame_id)
    msg.f = float(focal_px)
    msg.t = float(baseline_m)
    msg.valid_window.x_offset = int(min(max_disparity, w - 1))
    msg.valid_window.width = int(max(0, w - max_disparity))
    msg.valid_window.height = int(h)
    msg.min_disparity = float(min_disparity)
    msg.max_disparity = float(max_disparity)
    msg.delta_d = 1.0 / 16.0
    return msg


_CLOUD_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])


def points_to_cloud(
    points: np.ndarray,
    colors: np.ndarray | None = None,
    *,
    frame_id: str = "",
    stamp: Time | None = None,
) -> PointCloud2:
    """(N, 3) float [m] (+ (N, 3) RGB or (N,) grey uint8) -> an unorganised
    ``sensor_msgs/PointCloud2`` with float32 x, y, z and rgb packed in a uint32 (0x00RRGGBB)."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise MessageError(f"points must be (N, 3), got {pts.shape}")
    n = pts.shape[0]
    rec = np.zeros(n, dtype=_CLOUD_DTYPE)
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    if colors is not None:
        c = np.asarray(colors).astype(np.uint32)
        if c.ndim == 1:
            c = np.repeat(c[:, None], 3, axis=1)
        if c.shape != (n, 3):
            raise MessageError(f"colors must be (N, 3) or (N,) for {n} points, got {c.shape}")
        rec["rgb"] = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
    msg = PointCloud2()
    msg.header = _header(frame_id, stamp)
    msg.height, msg.width = 1, n
    msg.fields = [PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, name in enumerate(("x", "y", "z", "rgb"))]
    msg.is_bigendian = False
    msg.point_step = _CLOUD_DTYPE.itemsize
    msg.row_step = _CLOUD_DTYPE.itemsize * n
    msg.data = rec.tobytes()
    msg.is_dense = True
    return msg


def cloud_to_points(msg: PointCloud2) -> tuple[np.ndarray, np.ndarray]:
    """A cloud of :func:`points_to_cloud`'s layout -> ((N, 3) float32 [m], (N, 3) uint8 RGB)."""
    names = [(f.name, int(f.offset)) for f in msg.fields]
    if names != [("x", 0), ("y", 4), ("z", 8), ("rgb", 12)] or int(msg.point_step) != _CLOUD_DTYPE.itemsize:
        raise MessageError(f"point cloud fields {names} (point_step {msg.point_step}) are not x, y, z, rgb "
                           "at offsets 0, 4, 8, 12 of 16 bytes")
    if msg.is_bigendian:
        raise MessageError("big-endian point clouds are not supported")
    n = int(msg.width) * int(msg.height)
    if len(msg.data) != n * _CLOUD_DTYPE.itemsize:
        raise MessageError(f"point cloud data has {len(msg.data)} bytes, expected {n} points x 16")
    rec = np.frombuffer(msg.data, dtype=_CLOUD_DTYPE)
    xyz = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float32)
    rgb = rec["rgb"]
    colors = np.stack([(rgb >> 16) & 255, (rgb >> 8) & 255, rgb & 255], axis=1).astype(np.uint8)
    return xyz, colors


# --------------------------------------------------------------------------------------
# Poses
# --------------------------------------------------------------------------------------


def yaw_to_quaternion(yaw: float) -> Quaternion:
    x, y, z, w = geometry.yaw_to_quaternion(yaw)
    return Quaternion(x=x, y=y, z=z, w=w)


def quaternion_to_yaw(q: Quaternion) -> float:
    """Heading [rad] of a quaternion (the rotation's projection on the z axis)."""
    try:
        return geometry.quaternion_to_yaw((q.x, q.y, q.z, q.w))
    except ValueError as exc:
        raise MessageError(str(exc)) from None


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


def _finite3(v, what: str) -> tuple[float, float, float]:
    out = (float(v.x), float(v.y), float(v.z))
    if not all(math.isfinite(a) for a in out):
        raise MessageError(f"{what} {out} is not finite")
    return out


def odometry_to_msg(
    position: Sequence[float],
    orientation_xyzw: Sequence[float],
    twist: Sequence[float],
    *,
    frame_id: str,
    child_frame_id: str,
    stamp: Time | None = None,
    pose_variances: dict[int, float] | None = None,
) -> Odometry:
    """A ``nav_msgs/Odometry``: ``position`` (3,) [m] and ``orientation_xyzw`` (4,) of
    ``child_frame_id`` in ``frame_id``, ``twist`` (6,) linear [m/s] then angular [rad/s] in
    ``child_frame_id``; ``pose_variances`` {index of the 6x6 row-major covariance: value}."""
    msg = Odometry()
    msg.header = _header(frame_id, stamp)
    msg.child_frame_id = child_frame_id
    for i, v in (pose_variances or {}).items():
        msg.pose.covariance[i] = float(v)
    return update_odometry(msg, position, orientation_xyzw, twist, stamp=msg.header.stamp)


def update_odometry(msg: Odometry, position: Sequence[float], orientation_xyzw: Sequence[float],
                    twist: Sequence[float], *, stamp: Time) -> Odometry:
    """Set the stamp, pose and twist of ``msg`` (as :func:`odometry_to_msg` takes them), its
    frames and covariance kept: a node that publishes odometry at sensor rate builds the
    message once and reuses it (rclpy serialises a message when it is published)."""
    msg.header.stamp = stamp
    p = msg.pose.pose
    p.position.x, p.position.y, p.position.z = (float(v) for v in position)
    o = p.orientation
    o.x, o.y, o.z, o.w = (float(v) for v in orientation_xyzw)
    tw = msg.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = (float(v) for v in twist[:3])
    tw.angular.x, tw.angular.y, tw.angular.z = (float(v) for v in twist[3:6])
    return msg


def odometry_to_arrays(msg: Odometry) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """An odometry message's pose: (position x, y, z [m], orientation x, y, z, w), Python
    floats. Raises :class:`MessageError` when a value is not finite."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    xyz = _finite3(p, "odometry position")
    xyzw = (float(q.x), float(q.y), float(q.z), float(q.w))
    if not all(math.isfinite(a) for a in xyzw):
        raise MessageError(f"odometry orientation {xyzw} is not finite")
    return xyz, xyzw


def transform_to_msg(
    parent: str,
    child: str,
    translation: Sequence[float],
    rotation_xyzw: Sequence[float],
    stamp: Time | None = None,
) -> TransformStamped:
    """A ``geometry_msgs/TransformStamped``: ``child`` in ``parent``, translation [m]."""
    t = TransformStamped()
    t.header = _header(parent, stamp)
    t.child_frame_id = child
    tr, r = t.transform.translation, t.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in translation)
    r.x, r.y, r.z, r.w = (float(v) for v in rotation_xyzw)
    return t


# --------------------------------------------------------------------------------------
# The robot's senses: joint states, IMU, sole wrenches
# --------------------------------------------------------------------------------------


def joint_state_to_msg(
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float] = (),
    effort: Sequence[float] = (),
    *,
    stamp: Time | None = None,
) -> JointState:
    """A ``sensor_msgs/JointState``: positions [rad], velocities [rad/s], efforts [N m]."""
    msg = JointState()
    msg.header = _header("", stamp)
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def imu_to_msg(
    angular_velocity: Sequence[float],
    linear_acceleration: Sequence[float],
    *,
    frame_id: str,
    stamp: Time | None = None,
    angular_velocity_variance: float = 0.0,
    linear_acceleration_variance: float = 0.0,
) -> Imu:
    """A ``sensor_msgs/Imu`` without orientation (``orientation_covariance[0] = -1``):
    angular velocity [rad/s], specific force [m/s^2], each with one variance per axis."""
    msg = Imu()
    msg.header = _header(frame_id, stamp)
    msg.orientation_covariance[0] = -1.0
    w, a = msg.angular_velocity, msg.linear_acceleration
    w.x, w.y, w.z = (float(v) for v in angular_velocity)
    a.x, a.y, a.z = (float(v) for v in linear_acceleration)
    for i in (0, 4, 8):
        msg.angular_velocity_covariance[i] = float(angular_velocity_variance)
        msg.linear_acceleration_covariance[i] = float(linear_acceleration_variance)
    return msg


def imu_to_arrays(msg: Imu) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """An IMU sample: (angular velocity [rad/s], linear acceleration [m/s^2]), as read
    (the estimator checks them)."""
    w, a = msg.angular_velocity, msg.linear_acceleration
    return (float(w.x), float(w.y), float(w.z)), (float(a.x), float(a.y), float(a.z))


def wrench_to_msg(
    force: Sequence[float],
    torque: Sequence[float],
    *,
    frame_id: str,
    stamp: Time | None = None,
) -> WrenchStamped:
    """A ``geometry_msgs/WrenchStamped``: force [N], torque [N m] in ``frame_id``."""
    msg = WrenchStamped()
    msg.header = _header(frame_id, stamp)
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z = (float(v) for v in force)
    t.x, t.y, t.z = (float(v) for v in torque)
    return msg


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
