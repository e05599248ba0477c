"""Stereo node: a synchronised image pair in, ``/disparity``, ``/depth`` and ``/points`` out.

Subscribes ``/stereo/{left,right}/image_raw`` (rgb8, bgr8, mono8, rgba8, bgra8) and
``/stereo/{left,right}/camera_info``; pairs images whose stamps lie within
``sync_tolerance_s`` (the rest are dropped and counted as ``unmatched_frames``); hands the
newest pair to a worker thread that rectifies it (from camera_info, or the residual
vertical offset), matches it with :func:`ntuhr_vision.matching.compute_disparity` and
publishes:

* ``/disparity`` ``stereo_msgs/DisparityImage`` (32FC1 [px]; invalid pixels below
  ``min_disparity``),
* ``/depth`` ``sensor_msgs/Image`` 32FC1 [m] in the left optical frame, NaN = unknown,
* ``/points`` ``sensor_msgs/PointCloud2`` (x, y, z float32 [m], rgb packed float32).

``/disparity`` and ``/points`` are built and published only while someone subscribes to them.

Callbacks only convert and pair, so they keep serving while a frame is matched; if frames
arrive faster than they are matched the older pending pair is replaced (``dropped_busy``).
Bad input (sizes that differ, an unsupported encoding, missing or inconsistent
camera_info, stamps that go back in time or are older than ``max_age_s``) is logged and
reported on ``/diagnostics``; the node keeps running.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from stereo_msgs.msg import DisparityImage

from ntuhr_bringup.conversions import (
    array_to_image,
    camera_info_to_data,
    disparity_to_msg,
    image_to_rgb,
    points_to_cloud,
    stamp_to_ns,
)
from ntuhr_bringup.rate import RateCheck
from ntuhr_bringup.runtime import (
    QOS_SENSOR,
    Diagnostics,
    LatestWorker,
    config_from_parameters,
    declare_parameters,
    float_range,
    int_range,
    run_node,
)
from ntuhr_bringup.validate import InputGuard, check_image
from ntuhr_vision import compiled
from ntuhr_vision.calibration import CameraInfoData, ideal_camera_infos, stereo_camera
from ntuhr_vision.depth import StereoCamera, depth_to_points, disparity_to_depth
from ntuhr_vision.errors import CameraInfoError, InvalidImageError, VisionError
from ntuhr_vision.matching import MatcherConfig, StereoResult, compute_disparity
from ntuhr_vision.rectify import (
    OffsetConfig,
    RectificationMaps,
    estimate_vertical_offset,
    shift_vertical,
)

# name -> (default, description, ParameterDescriptor extras)
PARAMETERS: dict[str, tuple[Any, str, dict]] = {
    "method": ("asw", "matcher: 'asw' (our real-time colour-weighted pipeline), 'report' (section 3 as written: seconds per frame) or 'sgbm' (OpenCV)", {}),
    "aggregation": ("recursive", "support-weight aggregation: 'recursive', 'guided' or 'exact' (slow)", {}),
    "num_disparities": (64, "disparities searched [px]", {"integer_range": int_range(2, 256)}),
    "min_disparity": (0, "first disparity searched [px]", {"integer_range": int_range(0, 256)}),
    "levels": (0, "pyramid levels of the winner-update candidate search (SAD block 2**levels px); "
                  "0 = full search", {"integer_range": int_range(0, 4)}),
    "lr_mode": ("shift", "right-view disparity of the left-right check: 'shift' or 'mirror'", {}),
    "uniqueness": (0.15, "a match's cost must be below the runner-up's * (1 - uniqueness); 0 = off. "
                   "Keeps surfaces nearer than the search range reaches (disparity > num_disparities) out "
                   "of /depth: their best match is no better than the rest",
                   {"floating_point_range": float_range(0.0, 0.9)}),
    "fill_occlusions": (True, "fill occluded / mismatched pixels of /disparity from the background", {}),
    "depth_from_filled": (False, "true: /depth and /points include filled pixels; false: checked matches only", {}),
    "max_depth_m": (5.0, "farther depths are published as NaN [m]", {"floating_point_range": float_range(0.1, 100.0)}),
    "points_stride": (2, "keep every n-th pixel per axis in /points", {"integer_range": int_range(1, 16)}),
    "sync_tolerance_s": (0.005, "max stamp difference of a left/right pair [s]",
                         {"floating_point_range": float_range(0.0, 1.0)}),
    "max_age_s": (0.0, "drop pairs older than this relative to the node clock [s]; 0 = off",
                  {"floating_point_range": float_range(0.0, 60.0)}),
    "rectify": ("calibration", "'calibration' (undistort + rectify from camera_info when it is not "
                "already rectified), 'vertical_offset' (estimate and remove the residual row offset) "
                "or 'none'", {}),
    "use_default_camera_info": (False, "use NTUHR-II's nominal head cameras when no camera_info arrives",
                                {"read_only": True}),
    "optical_frame": ("", "frame_id of the outputs; empty = the left image's frame_id", {}),
    "max_image_pixels": (4_000_000, "largest image (and camera_info size) accepted [px]; larger ones are refused",
                         {"integer_range": int_range(1, 100_000_000)}),
    "time_jump_tolerance_s": (1.0, "an image stamped this much before the last pair starts a new time line "
                              "(a restarted simulation, a looped bag): the pairing is reset [s]",
                              {"floating_point_range": float_range(0.0, 3600.0)}),
}

#: image encodings the matcher takes (colour or grey, 8 bit)
IMAGE_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "8UC1", "8UC3")


def matcher_config_from(values: dict[str, Any]) -> MatcherConfig:
    """The MatcherConfig of a parameter dict (raises ConfigError with the reason)."""
    levels = int(values["levels"])
    wus = {"search": "wus", "levels": levels} if levels > 0 else {"search": "full"}
    return config_from_parameters(MatcherConfig, values, ("method", "aggregation", "num_disparities", "min_disparity",
                                                          "lr_mode", "uniqueness", "fill_occlusions"), **wus)


@dataclass
class _Frame:
    stamp_ns: int
    msg: Image


class StereoNode(Node):
    """The stereo pipeline as a ROS node (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("ntuhr_stereo", **kwargs)
        self._values = declare_parameters(self, PARAMETERS)
        self._check_choices(self._values)
        self._config = matcher_config_from(self._values)  # ConfigError(ValueError): exit 2
        self.add_on_set_parameters_callback(self._on_set_parameters)
        # the matcher's compiled loops: built on first use and cached (numba); paid here,
        # before the first pair, rather than by it
        spent = compiled.ensure_compiled()
        if spent > 1.0:
            self.get_logger().info(f"matcher kernels ready in {spent:.1f} s (numba, cached)")

        self.diag = Diagnostics(self, "stereo")
        self.guard = InputGuard(self, self.diag, level="error")
        self._lock = threading.Lock()
        self._frames: dict[str, deque[_Frame]] = {"left": deque(), "right": deque()}
        self._infos: dict[str, CameraInfoData | None] = {"left": None, "right": None}
        self._last_pair_ns = -1
        self._maps: tuple[tuple, RectificationMaps | None] | None = None
        self._offsets: deque[float] = deque(maxlen=15)
        self._offset_frames = 0
        self.last_result: StereoResult | None = None
        self.processed = 0
        self.rate = RateCheck("depth")  # pairs matched vs pairs formed, per second of their stamps

        group = MutuallyExclusiveCallbackGroup()
        for side in ("left", "right"):
            image, info = f"/stereo/{side}/image_raw", f"/stereo/{side}/camera_info"
            self.create_subscription(Image, image, self.guard.guarded(
                image, lambda m, s=side: self._on_image(s, m), counter="bad_input"), QOS_SENSOR, callback_group=group)
            self.create_subscription(CameraInfo, info, self.guard.guarded(
                info, lambda m, s=side: self._on_info(s, m), counter="bad_input"), QOS_SENSOR, callback_group=group)
        self.pub_disparity = self.create_publisher(DisparityImage, "/disparity", QOS_SENSOR)
        self.pub_depth = self.create_publisher(Image, "/depth", QOS_SENSOR)
        self.pub_points = self.create_publisher(PointCloud2, "/points", QOS_SENSOR)

        self._worker: LatestWorker[tuple[_Frame, _Frame]] = LatestWorker(
            self._work, name="stereo-matcher", on_error=self._internal_error)
        self.diag.ok("waiting for images")

    # ------------------------------------------------------------------ parameters

    @staticmethod
    def _check_choices(values: dict[str, Any]) -> None:
        if values["rectify"] not in ("calibration", "vertical_offset", "none"):
            raise ValueError(f"rectify {values['rectify']!r} is not 'calibration', 'vertical_offset' or 'none'")

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = dict(self._values)
        for p in params:
            if p.name in values:
                values[p.name] = p.value
        try:
            self._check_choices(values)
            config = matcher_config_from(values)
        except (VisionError, ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._values = values
        self._config = config
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ callbacks

    def _on_info(self, side: str, msg: CameraInfo) -> None:
        try:
            info = camera_info_to_data(msg, max_pixels=int(self._values["max_image_pixels"]))
        except ValueError as exc:
            self._report_bad(str(exc))
            return
        with self._lock:
            self._infos[side] = info

    def _on_image(self, side: str, msg: Image) -> None:
        try:
            check_image(msg, max_pixels=int(self._values["max_image_pixels"]), encodings=IMAGE_ENCODINGS)
        except ValueError as exc:
            self._report_bad(f"/stereo/{side}/image_raw rejected: {exc}")
            return
        frame = _Frame(stamp_to_ns(msg.header.stamp), msg)
        tol_ns = int(float(self._values["sync_tolerance_s"]) * 1e9)
        jump_ns = int(float(self._values["time_jump_tolerance_s"]) * 1e9)
        other = "right" if side == "left" else "left"
        pair = None
        jumped = False
        with self._lock:
            if frame.stamp_ns < self._last_pair_ns - jump_ns:
                # a new time line (the simulation restarted, a looped bag): nothing of the
                # old one can pair with it, and its last pair must not hold every frame back
                jumped, last = True, self._last_pair_ns
                self._last_pair_ns = -1
                for q in self._frames.values():
                    q.clear()
            if frame.stamp_ns <= self._last_pair_ns:
                stale = True
            else:
                stale = False
                mine, theirs = self._frames[side], self._frames[other]
                mine.append(frame)
                best = min(theirs, key=lambda f: abs(f.stamp_ns - frame.stamp_ns), default=None)
                if best is not None and abs(best.stamp_ns - frame.stamp_ns) <= tol_ns:
                    # everything older than the pair can never be paired any more; the
                    # other side's newer frames wait for their own partners
                    older = sum(1 for f in mine if f.stamp_ns < frame.stamp_ns)
                    older += sum(1 for f in theirs if f.stamp_ns < best.stamp_ns)
                    newer = [f for f in theirs if f.stamp_ns > best.stamp_ns]
                    mine.clear()
                    theirs.clear()
                    theirs.extend(newer)
                    pair = (frame, best) if side == "left" else (best, frame)
                    self._last_pair_ns = max(frame.stamp_ns, best.stamp_ns)
                else:
                    # each side arrives in stamp order: a frame is orphaned once the other
                    # side has moved past it by more than the tolerance
                    older = 0
                    for a, b in ((mine, theirs), (theirs, mine)):
                        newest = b[-1].stamp_ns if b else None
                        while a and newest is not None and a[0].stamp_ns + tol_ns < newest:
                            a.popleft()
                            older += 1
                    while len(mine) > 8:
                        mine.popleft()
                        older += 1
        if jumped:
            self.diag.count("time_jumps")
            text = (f"time jumped back from {last * 1e-9:.3f} s to {frame.stamp_ns * 1e-9:.3f} s "
                    f"({side} image): pairing reset")
            self.get_logger().warn(text)
            self.diag.warn(text)
        if stale:
            self._report_bad(f"{side} image stamped {frame.stamp_ns * 1e-9:.3f} s is not newer than the "
                             f"last pair ({self._last_pair_ns * 1e-9:.3f} s): dropped", level="warn")
            self.diag.count("stale_frames")
            return
        if older:
            self.diag.count("unmatched_frames", older)
        if pair is not None:
            self.rate.arrived(pair[0].stamp_ns * 1e-9)
            if self._worker.submit(pair):
                self.diag.count("dropped_busy")

    # ------------------------------------------------------------------ worker

    def _work(self, pair: tuple[_Frame, _Frame]) -> None:
        try:
            self._process(*pair)
        except (VisionError, ValueError) as exc:  # ImageConversionError is a ValueError
            self._report_bad(str(exc))

    def _internal_error(self, exc: Exception) -> None:
        """A bug in the worker: said, and the worker goes on with the next pair (unless the
        node is shutting down: a pair still matching when the context went away fails on its
        publishers, which is no bug)."""
        if not self.context.ok():
            return
        self.get_logger().error(f"stereo worker: {type(exc).__name__}: {exc}")
        self.diag.error(f"internal error: {type(exc).__name__}: {exc}")

    def _report_bad(self, text: str, level: str = "error") -> None:
        self.get_logger().warn(text, throttle_duration_sec=2.0)
        self.diag.count("bad_input")
        self.diag.count("rejected_messages")
        self.diag.set(level, text, last_rejected=text)

    def _cameras(self, width: int, height: int) -> tuple[CameraInfoData, CameraInfoData]:
        with self._lock:
            left, right = self._infos["left"], self._infos["right"]
        if left is None or right is None:
            if not self._values["use_default_camera_info"]:
                missing = " and ".join(s for s in ("left", "right") if self._infos[s] is None)
                raise CameraInfoError(f"no camera_info received on /stereo/{missing}/camera_info yet")
            left, right = ideal_camera_infos()
            if (left.width, left.height) != (width, height):
                cam = StereoCamera().scaled(width, height)
                left, right = ideal_camera_infos(width, height, cam.fx, cam.cx, cam.cy, cam.baseline_m)
        for name, info in (("left", left), ("right", right)):
            if (info.width, info.height) != (width, height):
                raise CameraInfoError(f"{name} camera_info is {info.width}x{info.height} but the images "
                                      f"are {width}x{height}")
        return left, right

    def _rectify(self, left: np.ndarray, right: np.ndarray, infos: tuple[CameraInfoData, CameraInfoData]
                 ) -> tuple[np.ndarray, np.ndarray]:
        mode = self._values["rectify"]
        if mode == "calibration":
            # camera_info streams with every frame: rebuild the maps only when it changes
            key = tuple(np.concatenate([i.k.ravel(), i.d, i.r.ravel(), i.p.ravel()]).tobytes()
                        for i in infos)
            if self._maps is None or self._maps[0] != key:
                maps = None if RectificationMaps.is_identity(*infos) else RectificationMaps(*infos)
                self._maps = (key, maps)
            maps = self._maps[1]
            return maps.rectify(left, right) if maps is not None else (left, right)
        if mode == "vertical_offset":
            # re-estimate every 10th frame; a running median rides over bad estimates
            if self._offset_frames % 10 == 0:
                try:
                    est = estimate_vertical_offset(
                        left, right, OffsetConfig(max_disparity_px=self._config.max_disparity))
                    self._offsets.append(est.offset_px)
                except VisionError:
                    pass  # too little texture this time: keep the old offset
            self._offset_frames += 1
            if self._offsets:
                off = float(np.median(self._offsets))
                if abs(off) > 0.25:
                    right = shift_vertical(right, off)
        return left, right

    def _process(self, lf: _Frame, rf: _Frame) -> None:
        t0 = time.perf_counter()
        max_age = float(self._values["max_age_s"])
        if max_age > 0:
            age = (self.get_clock().now().nanoseconds - lf.stamp_ns) * 1e-9
            if age > max_age:
                self.diag.count("stale_frames")
                raise InvalidImageError(f"pair is {age:.2f} s old (max_age_s {max_age}): dropped")
        left, right = image_to_rgb(lf.msg), image_to_rgb(rf.msg)
        if left.shape[:2] != right.shape[:2]:
            raise InvalidImageError(f"left image {left.shape[1]}x{left.shape[0]} and right image "
                                    f"{right.shape[1]}x{right.shape[0]} differ in size")
        h, w = left.shape[:2]
        infos = self._cameras(w, h)
        camera = stereo_camera(*infos)
        left, right = self._rectify(left, right, infos)
        cfg = self._config
        res = compute_disparity(left, right, cfg)
        self.last_result = res

        header = lf.msg.header
        if self._values["optical_frame"]:
            header.frame_id = str(self._values["optical_frame"])
        src = res.disparity if self._values["depth_from_filled"] else res.raw
        depth = disparity_to_depth(src, camera, min_disparity=max(0.0, cfg.min_disparity - 0.5),
                                   max_depth_m=float(self._values["max_depth_m"]))

        # /disparity and /points are built only for a subscriber (none in the default
        # bringup: mapping reads /depth); what is published is the same either way
        if self.pub_disparity.get_subscription_count():
            self.pub_disparity.publish(disparity_to_msg(
                res.disparity, focal_px=camera.fx, baseline_m=camera.baseline_m, min_disparity=cfg.min_disparity,
                max_disparity=cfg.max_disparity, frame_id=header.frame_id, stamp=header.stamp))
        self.pub_depth.publish(array_to_image(depth, "32FC1", stamp=header.stamp, frame_id=header.frame_id))
        if self.pub_points.get_subscription_count():
            pts, col = depth_to_points(depth, camera, stride=int(self._values["points_stride"]), colors=left)
            self.pub_points.publish(points_to_cloud(pts, col, frame_id=header.frame_id, stamp=header.stamp))

        self.processed += 1
        self.diag.count("frames")
        ms = (time.perf_counter() - t0) * 1e3
        self.rate.done(lf.stamp_ns * 1e-9)
        rate = self.rate.report(lf.stamp_ns * 1e-9)
        status = f"matching {w}x{h}, {cfg.num_disparities} disparities"
        (self.diag.ok if rate.ok else self.diag.warn)(
                     status if rate.ok else f"{status}; {rate.text}", **rate.values,
                     last_ms=f"{ms:.1f}", match_ms=f"{res.timings_ms.get('total', 0.0):.1f}",
                     valid_percent=f"{100 * res.valid_fraction:.1f}",
                     depth_percent=f"{100 * float(np.isfinite(depth).mean()):.1f}")

    def shutdown(self) -> None:
        self._worker.close()

    def destroy_node(self) -> None:
        self.shutdown()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(lambda: StereoNode(), args)


if __name__ == "__main__":
    sys.exit(main())
