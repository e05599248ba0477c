"""Checks on what a message may make a node do, shared by every node.

A node's subscription callbacks check their input first (house rule 6): a message that is
malformed, or that would make the node allocate or loop over more than its limits allow, is
refused with a reason before any work. :class:`InputGuard` turns each refusal into one
throttled log line, the ``rejected_messages`` counter and the ``last_rejected`` value on
``/diagnostics`` (plus a node-specific counter where the node already had one), and keeps any
exception a callback still raises from taking the node down.

The checks are plain functions over message fields (no conversion, no copy of the data):

* :func:`check_image` (encoding, sizes, ``step`` and data length, a pixel budget),
* :func:`camera_intrinsics` (every CameraInfo field a node relies on: finite, positive, sane),
* :func:`check_grid` (an OccupancyGrid's cells, resolution and data length against limits),
* :func:`check_count` (list lengths: footsteps, trajectory points),

and :class:`TimeJump` tells a node that time went backwards (a restarted simulation, a bag
played in a loop) so that it can drop the state that belongs to the old time line.

:func:`declared_parameters` reads the parameters a node module declares (defaults and
descriptors) without starting the node: the bringup schema checks config ranges against them.
"""

from __future__ import annotations

import functools
import importlib
import math
from collections.abc import Callable
from typing import Any

from ntuhr_bringup.conversions import ENCODINGS, SUPPORTED_ENCODINGS, MessageError
from ntuhr_common.camera import PinholeCamera

__all__ = [
    "InputGuard",
    "TimeJump",
    "camera_intrinsics",
    "check_count",
    "check_grid",
    "check_image",
    "declared_parameters",
]

#: the largest image side any node accepts, whatever its pixel budget [px]
MAX_IMAGE_SIDE_PX = 16384


# --------------------------------------------------------------------------------------
# Refusals on /diagnostics
# --------------------------------------------------------------------------------------


class InputGuard:
    """One place where a node refuses a message: a throttled log line, the counters
    ``rejected_messages`` (and ``counter`` if given) and ``last_rejected`` on /diagnostics.

    ``guarded(topic, callback)`` wraps a subscription callback: a :class:`ValueError`
    (:class:`MessageError` and every package's input errors derive from it) it raises is a
    refused message; any other exception is a bug, reported as an internal error, and the
    message is dropped the same way, so that the executor (and the node) keep running.
    """

    def __init__(self, node, diag, *, level: str = "warn", throttle_s: float = 2.0) -> None:
        self._node = node
        self._diag = diag
        self._level = level
        self._throttle_s = throttle_s

    @property
    def rejected(self) -> int:
        return self._diag.counter("rejected_messages")

    def reject(self, topic: str, reason: str, *, counter: str | None = None, level: str | None = None) -> None:
        text = f"{topic} rejected: {reason}"
        self._node.get_logger().warn(text, throttle_duration_sec=self._throttle_s)
        self._diag.count("rejected_messages")
        if counter:
            self._diag.count(counter)
        self._diag.set(level or self._level, text, last_rejected=text)

    def guarded(self, topic: str, callback: Callable[[Any], None], *, counter: str | None = None
                ) -> Callable[[Any], None]:
        @functools.wraps(callback)
        def run(msg: Any) -> None:
            try:
                callback(msg)
            except ValueError as exc:
                self.reject(topic, str(exc), counter=counter)
            except Exception as exc:  # noqa: BLE001 - a bug must not stop the node serving
                self.reject(topic, f"internal error {type(exc).__name__}: {exc}", counter=counter,
                            level="error")

        return run


# --------------------------------------------------------------------------------------
# Images
# --------------------------------------------------------------------------------------


def check_image(msg, *, max_pixels: int, encodings: tuple[str, ...] = SUPPORTED_ENCODINGS) -> tuple[int, int]:
    """Check a ``sensor_msgs/Image`` before it is converted; returns (height, width).

    Raises :class:`MessageError` for an encoding outside ``encodings``, an empty image, more
    than ``max_pixels`` pixels, a ``step`` shorter than a row, or a data length that is not
    ``step * height``.
    """
    enc = str(msg.encoding)
    if enc not in encodings:
        raise MessageError(f"image encoding {enc!r} is not one of {', '.join(encodings)}")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise MessageError(f"image is empty ({w}x{h})")
    if h > MAX_IMAGE_SIDE_PX or w > MAX_IMAGE_SIDE_PX or h * w > max_pixels:
        raise MessageError(f"image {w}x{h} exceeds the limit of {max_pixels} pixels")
    dtype, channels = ENCODINGS[enc]
    row = w * channels * dtype.itemsize
    if step < row or step > 16 * row:
        raise MessageError(f"image step {step} does not fit a {enc} row of width {w} ({row} bytes)")
    if len(msg.data) != step * h:
        raise MessageError(f"image data has {len(msg.data)} bytes, expected step*height = {step}*{h}")
    return h, w


# --------------------------------------------------------------------------------------
# CameraInfo
# --------------------------------------------------------------------------------------


def _finite(values, what: str) -> list[float]:
    try:
        out = [float(v) for v in values]
    except (TypeError, ValueError):
        raise MessageError(f"{what} is not numeric") from None
    if not all(math.isfinite(v) for v in out):
        raise MessageError(f"{what} {out} is not finite")
    return out


def camera_intrinsics(msg, *, max_pixels: int) -> PinholeCamera:
    """Check every CameraInfo field a node relies on and return the intrinsics.

    K, R, P and D must be finite and of their sizes (9, 9, 12, at most 16); fx, fy > 0; the
    principal point inside a generous margin of the image; 0 < width x height <= max_pixels.
    An all-zero K is an uncalibrated camera. Raises :class:`MessageError` naming the field.
    """
    w, h = int(msg.width), int(msg.height)
    if w <= 0 or h <= 0:
        raise MessageError(f"camera_info size {w}x{h} is empty")
    if w > MAX_IMAGE_SIDE_PX or h > MAX_IMAGE_SIDE_PX or w * h > max_pixels:
        raise MessageError(f"camera_info size {w}x{h} exceeds the limit of {max_pixels} pixels")
    for name, n in (("k", 9), ("r", 9), ("p", 12)):
        if len(getattr(msg, name)) != n:
            raise MessageError(f"camera_info {name.upper()} has {len(getattr(msg, name))} values, expected {n}")
    if len(msg.d) > 16:
        raise MessageError(f"camera_info D has {len(msg.d)} coefficients (at most 16)")
    k = _finite(msg.k, "camera_info K")
    _finite(msg.r, "camera_info R")
    _finite(msg.p, "camera_info P")
    _finite(msg.d, "camera_info D")
    if not any(k):
        raise MessageError("camera_info is uncalibrated (K is zero)")
    fx, fy, cx, cy = k[0], k[4], k[2], k[5]
    if not (fx > 0 and fy > 0):
        raise MessageError(f"camera_info focal lengths fx {fx}, fy {fy} must be positive")
    if not (-w <= cx <= 2 * w and -h <= cy <= 2 * h):
        raise MessageError(f"camera_info principal point ({cx}, {cy}) lies far outside the {w}x{h} image")
    return PinholeCamera(fx=fx, fy=fy, cx=cx, cy=cy, width=w, height=h)


# --------------------------------------------------------------------------------------
# Occupancy grids, lists
# --------------------------------------------------------------------------------------


def check_grid(msg, *, max_cells: int, min_resolution_m: float) -> None:
    """Check a ``nav_msgs/OccupancyGrid``'s size and resolution before it is converted.

    Raises :class:`MessageError` when width x height exceeds ``max_cells``, the resolution
    is not finite or below ``min_resolution_m``, or the data length differs from the cells.
    """
    info = msg.info
    w, h = int(info.width), int(info.height)
    if w <= 0 or h <= 0:
        raise MessageError(f"occupancy grid is empty ({w}x{h})")
    if w * h > max_cells:
        raise MessageError(f"occupancy grid {w}x{h} has {w * h} cells, more than the limit of {max_cells}")
    res = float(info.resolution)
    if not (math.isfinite(res) and res >= min_resolution_m):
        raise MessageError(f"occupancy grid resolution {res} m is below the limit of {min_resolution_m} m")
    if len(msg.data) != w * h:
        raise MessageError(f"occupancy grid has {len(msg.data)} cells, expected {w}x{h} = {w * h}")
    o = info.origin.position
    _finite((o.x, o.y, o.z), "occupancy grid origin")


def check_count(n: int, limit: int, what: str) -> None:
    """Raise :class:`MessageError` when a message carries more than ``limit`` ``what``."""
    if n > limit:
        raise MessageError(f"{n} {what} exceed the limit of {limit}")


# --------------------------------------------------------------------------------------
# Time going backwards
# --------------------------------------------------------------------------------------


class TimeJump:
    """Notices time going backwards by more than ``tolerance_s`` in a stream of stamps.

    ``update(stamp_ns)`` returns True on such a jump (the simulation restarted, a looped bag
    started again); the new stamp becomes the reference, so the new time line is followed.
    Smaller steps back (reordered messages) are not jumps.
    """

    def __init__(self, tolerance_s: float) -> None:
        if not (math.isfinite(tolerance_s) and tolerance_s >= 0):
            raise ValueError(f"time jump tolerance {tolerance_s} s must be finite and >= 0")
        self.tolerance_ns = int(tolerance_s * 1e9)
        self.latest_ns: int | None = None
        self.jumps = 0

    def update(self, stamp_ns: int) -> bool:
        latest = self.latest_ns
        if latest is not None and stamp_ns < latest - self.tolerance_ns:
            self.latest_ns = stamp_ns
            self.jumps += 1
            return True
        if latest is None or stamp_ns > latest:
            self.latest_ns = stamp_ns
        return False


# --------------------------------------------------------------------------------------
# Declared parameters (for the bringup schema)
# --------------------------------------------------------------------------------------


def declared_parameters(module_name: str) -> dict[str, tuple[Any, Any]]:
    """{name: (default, ParameterDescriptor)} of the node in ``module_name``, read from its
    ``PARAMETERS`` table ((default, text, extras) or (default, descriptor) rows). Nothing is
    started; a module without a table declares nothing."""
    from rcl_interfaces.msg import ParameterDescriptor

    table = getattr(importlib.import_module(module_name), "PARAMETERS", None)
    if not isinstance(table, dict):
        return {}
    out = {}
    for name, row in table.items():
        if len(row) == 3:
            default, text, extra = row
            out[name] = (default, ParameterDescriptor(description=text, **extra))
        else:
            out[name] = (row[0], row[1])
    return out


def descriptor_range(descriptor) -> tuple[float, float] | None:
    """The [lo, hi] of a descriptor's floating-point or integer range (None: no range)."""
    if descriptor is None:
        return None
    for r in list(descriptor.floating_point_range) + list(descriptor.integer_range):
        return (r.from_value, r.to_value)
    return None
