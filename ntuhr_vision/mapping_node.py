"""Mapping node: ``/depth`` + ``/odom`` (+ camera_info) -> ``/map`` for the planner.

Each depth image (32FC1 [m], NaN unknown) is integrated into a log-odds occupancy grid
(:class:`ntuhr_vision.mapping.OccupancyMapper`) at the base pose of the depth image's stamp:
the full odometry pose (``base_link``'s height, sway and tilt included) interpolated between
the two odometry messages around the stamp, or the nearest one within ``odom_tolerance_s``.
The camera pose is that base pose composed with the fixed camera mount (``camera_xyz_m``,
``camera_rpy_rad``: the left camera link in ``base_link``). Intrinsics come from
``/stereo/left/camera_info`` (or NTUHR-II's nominal head camera when
``use_default_camera_info``). The grid is published on ``/map`` (nav_msgs/OccupancyGrid,
transient-local) every ``1 / publish_rate_hz`` seconds once it has data. The map is built
in the odometry frame and labelled ``frame_id`` (default ``map``: map and odom coincide
until a localiser runs).
"""

from __future__ import annotations

import sys
import threading
from typing import Any

import numpy as np
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, Image

from ntuhr_bringup.conversions import (
    camera_info_to_data,
    image_to_array,
    map_to_occupancy_grid,
    odometry_to_arrays,
    stamp_to_ns,
)
from ntuhr_bringup.rate import RateCheck
from ntuhr_bringup.runtime import (
    QOS_DEFAULT,
    QOS_LATCHED,
    QOS_SENSOR,
    Diagnostics,
    declare_parameters,
    float_range,
    int_range,
    run_node,
)
from ntuhr_bringup.validate import InputGuard, TimeJump, check_image
from ntuhr_vision.depth import StereoCamera
from ntuhr_vision.errors import CameraInfoError, MappingError, VisionError
from ntuhr_vision.mapping import (
    CameraMount,
    MapperConfig,
    OccupancyMapper,
    PoseHistory,
    pose_matrix,
)


def _fr(lo: float, hi: float) -> dict:
    return {"floating_point_range": float_range(lo, hi)}


PARAMETERS: dict[str, tuple[Any, str, dict]] = {
    "resolution_m": (0.02, "cell size [m]", {**_fr(0.005, 1.0), "read_only": True}),
    "width_m": (6.0, "map extent along x [m]", {**_fr(0.1, 200.0), "read_only": True}),
    "height_m": (6.0, "map extent along y [m]", {**_fr(0.1, 200.0), "read_only": True}),
    "origin_x_m": (-3.0, "world x of the lower-left corner [m]", {"read_only": True}),
    "origin_y_m": (-3.0, "world y of the lower-left corner [m]", {"read_only": True}),
    "frame_id": ("map", "frame of /map", {"read_only": True}),
    "camera_xyz_m": ([0.0399, 0.03, 0.1515], "left camera link in base_link [m] (x fwd, y left, z up)",
                     {"read_only": True}),
    "camera_rpy_rad": ([0.0, 0.4363, 0.0], "left camera link in base_link: roll, pitch (down > 0), yaw [rad]",
                       {"read_only": True}),
    "obstacle_min_height_m": (0.03, "points higher than this above the floor are obstacles [m]",
                              {**_fr(0.005, 1.0), "read_only": True}),
    "obstacle_max_height_m": (0.6, "points higher than this are ignored [m]", {**_fr(0.01, 5.0), "read_only": True}),
    "max_range_m": (2.0, "farther points are ignored [m]", {**_fr(0.2, 20.0), "read_only": True}),
    "pixel_stride": (4, "use every n-th depth pixel per axis",
                     {"integer_range": int_range(1, 16), "read_only": True}),
    "min_points_per_hit": (2, "obstacle points a cell needs in one frame to count as hit",
                           {"integer_range": int_range(1, 100), "read_only": True}),
    "occupied_probability": (0.65, "occupancy probability above which a cell is reported occupied (one frame's hit gives 0.70, two 0.85)",
                             {**_fr(0.51, 0.99), "read_only": True}),
    "publish_rate_hz": (1.0, "/map publication rate [Hz]", {**_fr(0.05, 20.0), "read_only": True}),
    "odom_tolerance_s": (0.1, "max stamp difference between a depth image and its odometry [s]",
                         _fr(0.0, 5.0)),
    "use_default_camera_info": (False, "use NTUHR-II's nominal head camera without camera_info",
                                {"read_only": True}),
    "max_image_pixels": (4_000_000, "largest /depth image (and camera_info size) accepted [px]; larger ones are refused",
                         {"integer_range": int_range(1, 100_000_000), "read_only": True}),
    "time_jump_tolerance_s": (1.0, "/odom stamps going back by more than this are a new time line "
                              "(a restarted simulation, a looped bag): the odometry history is reset [s]",
                              _fr(0.0, 3600.0)),
}


class MappingNode(Node):
    """Depth + odometry -> occupancy grid (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("ntuhr_mapping", **kwargs)
        v = declare_parameters(self, PARAMETERS)
        self._v = v
        xyz, rpy = list(v["camera_xyz_m"]), list(v["camera_rpy_rad"])
        if len(xyz) != 3 or len(rpy) != 3:
            raise ValueError("camera_xyz_m and camera_rpy_rad need 3 values each")
        self.mapper = OccupancyMapper(
            MapperConfig(resolution_m=v["resolution_m"], width_m=v["width_m"], height_m=v["height_m"],
                         origin_x_m=v["origin_x_m"], origin_y_m=v["origin_y_m"], frame_id=v["frame_id"],
                         obstacle_min_height_m=v["obstacle_min_height_m"],
                         obstacle_max_height_m=v["obstacle_max_height_m"], max_range_m=v["max_range_m"],
                         pixel_stride=int(v["pixel_stride"]),
                         min_points_per_hit=int(v["min_points_per_hit"]),
                         occupied_threshold=float(v["occupied_probability"])),
            CameraMount(tuple(float(a) for a in xyz), tuple(float(a) for a in rpy)))
        self.diag = Diagnostics(self, "mapping")
        self._lock = threading.Lock()
        self._map_lock = threading.Lock()  # integrate (depth callback) vs to_map (timer)
        self._odom = PoseHistory()  # (4, 4) base_link in odom by stamp
        self._camera: StereoCamera | None = StereoCamera() if v["use_default_camera_info"] else None
        self._time = TimeJump(float(v["time_jump_tolerance_s"]))
        self.guard = InputGuard(self, self.diag)
        group = MutuallyExclusiveCallbackGroup()
        g = self.guard.guarded
        self.create_subscription(Image, "/depth", g("/depth", self._on_depth, counter="bad_input"), QOS_SENSOR,
                                 callback_group=group)
        self.create_subscription(Odometry, "/odom", g("/odom", self._on_odom, counter="bad_input"), QOS_DEFAULT)
        self.create_subscription(CameraInfo, "/stereo/left/camera_info",
                                 g("/stereo/left/camera_info", self._on_info, counter="bad_input"), QOS_SENSOR)
        self.pub_map = self.create_publisher(OccupancyGrid, "/map", QOS_LATCHED)
        self.create_timer(1.0 / float(v["publish_rate_hz"]), self.publish_map)
        self.integrated = 0
        self.rate = RateCheck("integrate")  # depth frames integrated vs arriving, per second of their stamps
        self.diag.ok("waiting for depth and odometry")

    def _on_info(self, msg: CameraInfo) -> None:
        k = camera_info_to_data(msg, max_pixels=int(self._v["max_image_pixels"])).k
        # back-projection needs the intrinsics only; the baseline is not used here
        cam = StereoCamera(fx=float(k[0, 0]), fy=float(k[1, 1]), cx=float(k[0, 2]), cy=float(k[1, 2]),
                           width=int(msg.width), height=int(msg.height))
        with self._lock:
            self._camera = cam

    def _check_time(self, ns: int) -> None:
        """An /odom stamp far behind the newest one starts a new time line: the odometry of
        the old one would place depth images at poses of another run. (Only /odom counts:
        /depth lags behind it by the matching time, which a loaded machine makes long.)"""
        with self._lock:
            jumped = self._time.update(ns)
            if jumped:
                self._odom = PoseHistory()
        if jumped:
            self.diag.count("time_jumps")
            text = f"time jumped back to {ns * 1e-9:.3f} s on /odom: odometry history reset"
            self.get_logger().warn(text)
            self.diag.warn(text)

    def _on_odom(self, msg: Odometry) -> None:
        ns = stamp_to_ns(msg.header.stamp)
        xyz, xyzw = odometry_to_arrays(msg)  # MessageError (a ValueError): refused
        pose = pose_matrix(*xyz, *xyzw)  # MappingError (a ValueError): refused
        self._check_time(ns)
        with self._lock:
            self._odom.add(ns, pose)

    def _pose_at(self, ns: int) -> np.ndarray:
        """base_link in odom at ``ns`` (:meth:`PoseHistory.pose_at`)."""
        tol = float(self.get_parameter("odom_tolerance_s").value)
        with self._lock:
            return self._odom.pose_at(ns, tol)

    def _on_depth(self, msg: Image) -> None:
        t = stamp_to_ns(msg.header.stamp) * 1e-9
        self.rate.arrived(t)
        try:
            if msg.encoding != "32FC1":
                raise MappingError(f"/depth encoding {msg.encoding!r}: expected 32FC1 metres")
            check_image(msg, max_pixels=int(self._v["max_image_pixels"]), encodings=("32FC1",))
            depth = image_to_array(msg)
            with self._lock:
                camera = self._camera
            # a well-formed frame the map cannot place (no camera yet, no odometry near its
            # stamp: start-up, a stalled estimator) is counted apart from bad input
            try:
                if camera is None:
                    raise CameraInfoError("no camera_info received on /stereo/left/camera_info yet")
                pose = self._pose_at(stamp_to_ns(msg.header.stamp))
            except (CameraInfoError, MappingError) as exc:
                self.guard.reject("/depth", str(exc), counter="unplaced_frames")
                return
            with self._map_lock:
                stats = self.mapper.integrate(depth, camera, pose)
        except (VisionError, ValueError) as exc:
            self.guard.reject("/depth", str(exc), counter="bad_input")
            return
        self.integrated += 1
        self.diag.count("frames")
        self.rate.done(t)
        rate = self.rate.report(t)
        (self.diag.ok if rate.ok else self.diag.warn)("mapping" if rate.ok else f"mapping; {rate.text}",
                                                      **rate.values, **{k: str(v) for k, v in stats.items()})

    def publish_map(self) -> None:
        with self._map_lock:
            if self.mapper.frames == 0:
                return
            m = self.mapper.to_map()
        grid = map_to_occupancy_grid(m, stamp=self.get_clock().now().to_msg())
        self.pub_map.publish(grid)


def main(args: list[str] | None = None) -> int:
    return run_node(lambda: MappingNode(), args)


if __name__ == "__main__":
    sys.exit(main())
