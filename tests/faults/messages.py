"""Hypothesis strategies for the fault suite: messages of every subscribed type.

``bad_*`` strategies start from a good message and break it in one way that every node
must refuse (a non-finite number, sizes that disagree, an absurd size, a wrong encoding or
frame); ``any_*`` strategies fill the fields with anything, and a node must merely survive
them. ``good_*`` builders make the message a node serves.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import PoseStamped
from hypothesis import strategies as st
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import CameraInfo, Image
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from ntuhr_bringup.conversions import (
    array_to_image,
    map_to_occupancy_grid,
    ns_to_stamp,
    pose2d_to_pose,
)
from ntuhr_common.types import OccupancyMap, Pose2D

NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
STAMP_NS = st.integers(0, 2**40)


def _stamp(msg, ns: int):
    msg.header.stamp = ns_to_stamp(ns)
    return msg


# ----------------------------------------------------------------------------- images
def good_image(width: int = 32, height: int = 24, encoding: str = "rgb8", ns: int = 1_000_000_000,
               frame_id: str = "left_camera_optical_frame", seed: int = 0) -> Image:
    rng = np.random.default_rng(seed)
    if encoding == "32FC1":
        arr = rng.uniform(0.3, 2.0, (height, width)).astype(np.float32)
    else:
        arr = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    return array_to_image(arr, encoding, stamp=ns_to_stamp(ns), frame_id=frame_id)


@st.composite
def bad_images(draw, encoding: str = "rgb8", max_pixels: int = 4_000_000) -> Image:
    """An image of ``encoding`` broken in one way the node must refuse."""
    msg = good_image(draw(st.integers(2, 24)), draw(st.integers(2, 24)), encoding)
    fault = draw(st.sampled_from(["encoding", "width0", "height0", "short", "long", "step", "huge"]))
    if fault == "encoding":
        msg.encoding = draw(st.sampled_from(["16UC1", "yuv422", "", "rgb16", "32FC3", "mono16"]))
    elif fault == "width0":
        msg.width = 0
    elif fault == "height0":
        msg.height = 0
    elif fault == "short":
        msg.data = bytes(msg.data)[: draw(st.integers(0, len(msg.data) - 1))]
    elif fault == "long":
        msg.data = bytes(msg.data) + bytes(draw(st.integers(1, 64)))
    elif fault == "step":
        msg.step = draw(st.integers(0, msg.step - 1))
    else:  # absurd sizes with a little data: must be refused before anything is allocated
        msg.width = draw(st.integers(max_pixels // 1000 + 1, 2**31 - 1))
        msg.height = draw(st.integers(1001, 2**31 - 1))
    return msg


@st.composite
def any_images(draw) -> Image:
    msg = Image()
    msg.encoding = draw(st.sampled_from(["rgb8", "bgr8", "mono8", "32FC1", "16UC1", "rgba8", "junk", ""]))
    msg.width = draw(st.integers(0, 40) | st.integers(0, 2**32 - 1))
    msg.height = draw(st.integers(0, 40) | st.integers(0, 2**32 - 1))
    msg.step = draw(st.integers(0, 200) | st.integers(0, 2**32 - 1))
    msg.is_bigendian = draw(st.integers(0, 1))
    msg.data = draw(st.binary(max_size=4096))
    return _stamp(msg, draw(STAMP_NS))


# ----------------------------------------------------------------------------- camera_info
def good_camera_info(side: str = "left", width: int = 320, height: int = 240, fx: float = 277.13,
                     ns: int = 1_000_000_000) -> CameraInfo:
    cx, cy, baseline = (width - 1) / 2, (height - 1) / 2, 0.06
    msg = CameraInfo()
    msg.header.frame_id = f"{side}_camera_optical_frame"
    msg.width, msg.height = width, height
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [fx, 0.0, cx, 0.0, fx, cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    tx = 0.0 if side == "left" else -fx * baseline
    msg.p = [fx, 0.0, cx, tx, 0.0, fx, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return _stamp(msg, ns)


@st.composite
def bad_camera_infos(draw, side: str = "left") -> CameraInfo:
    """A camera_info broken in one field the nodes rely on (issue 15: fx NaN, fy 0, a
    non-finite principal point, width 0, and more)."""
    msg = good_camera_info(side)
    k, p = list(msg.k), list(msg.p)
    fault = draw(st.sampled_from(["fx", "fy", "cx", "cy", "width", "height", "k_len", "d", "r", "p", "zero_k"]))
    if fault in ("fx", "fy"):
        k[0 if fault == "fx" else 4] = draw(NON_FINITE | st.sampled_from([0.0, -1.0, -277.0]))
    elif fault in ("cx", "cy"):
        k[2 if fault == "cx" else 5] = draw(NON_FINITE)
    elif fault == "width":
        msg.width = draw(st.sampled_from([0, 2**31]))
    elif fault == "height":
        msg.height = draw(st.sampled_from([0, 2**31]))
    elif fault == "k_len":
        k = k[: draw(st.integers(0, 8))]
    elif fault == "d":
        msg.d = [0.0, draw(NON_FINITE), 0.0, 0.0, 0.0]
    elif fault == "r":
        r = list(msg.r)
        r[draw(st.integers(0, 8))] = draw(NON_FINITE)
        msg.r = r
    elif fault == "p":
        p[draw(st.integers(0, 11))] = draw(NON_FINITE)
    else:
        k = [0.0] * 9
    msg.k, msg.p = k, p
    return msg


@st.composite
def any_camera_infos(draw) -> CameraInfo:
    msg = CameraInfo()
    msg.width = draw(st.integers(0, 2**32 - 1))
    msg.height = draw(st.integers(0, 2**32 - 1))
    msg.k = draw(st.lists(ANY_FLOAT, min_size=9, max_size=9))
    msg.p = draw(st.lists(ANY_FLOAT, min_size=12, max_size=12))
    msg.r = draw(st.lists(ANY_FLOAT, min_size=9, max_size=9))
    msg.d = draw(st.lists(ANY_FLOAT, max_size=20))
    msg.header.frame_id = draw(st.sampled_from(["", "left_camera_optical_frame", "x"]))
    return _stamp(msg, draw(STAMP_NS))


# ----------------------------------------------------------------------------- poses
def good_odometry(pose: Pose2D, ns: int = 1_000_000_000, z: float = 0.0, frame: str = "odom") -> Odometry:
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = frame, "base_link"
    msg.pose.pose = pose2d_to_pose(pose, z=z)
    return _stamp(msg, ns)


@st.composite
def bad_odometry(draw) -> Odometry:
    msg = good_odometry(Pose2D(0.0, 0.0, 0.0))
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    fault = draw(st.sampled_from(["x", "y", "z", "q_nan", "q_zero"]))
    if fault in ("x", "y", "z"):
        setattr(p, fault, draw(NON_FINITE))
    elif fault == "q_nan":
        setattr(q, draw(st.sampled_from("xyzw")), draw(NON_FINITE))
    else:
        q.x = q.y = q.z = q.w = 0.0
    return msg


@st.composite
def any_odometry(draw) -> Odometry:
    msg = Odometry()
    msg.header.frame_id = draw(st.sampled_from(["odom", "map", "", "base_link"]))
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = draw(st.lists(ANY_FLOAT, min_size=7, max_size=7))
    tw = msg.twist.twist
    tw.linear.x, tw.angular.z = draw(ANY_FLOAT), draw(ANY_FLOAT)
    return _stamp(msg, draw(STAMP_NS))


def good_goal(x: float, y: float, yaw: float = 0.0, frame: str = "map") -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose = pose2d_to_pose(Pose2D(x, y, yaw))
    return msg


@st.composite
def bad_goals(draw) -> PoseStamped:
    msg = good_goal(1.0, 1.0)
    fault = draw(st.sampled_from(["frame", "x", "y", "q_zero", "q_nan"]))
    if fault == "frame":
        msg.header.frame_id = draw(st.sampled_from(["odom", "", "world"]))
    elif fault in ("x", "y"):
        setattr(msg.pose.position, fault, draw(NON_FINITE))
    elif fault == "q_zero":
        o = msg.pose.orientation
        o.x = o.y = o.z = o.w = 0.0
    else:
        setattr(msg.pose.orientation, draw(st.sampled_from("xyzw")), draw(NON_FINITE))
    return msg


# ----------------------------------------------------------------------------- grids
def good_grid(n: int = 40, resolution: float = 0.05, frame: str = "map") -> OccupancyGrid:
    data = np.zeros((n, n), np.int8)
    msg = map_to_occupancy_grid(OccupancyMap(data, resolution))
    msg.header.frame_id = frame
    return msg


@st.composite
def bad_grids(draw) -> OccupancyGrid:
    """A map broken in one way: issue 15's tiny resolutions (1e-4 m, 1e-5 m), more cells
    than data, absurd sizes, values outside -1..100, a non-finite origin, a wrong frame."""
    msg = good_grid(draw(st.integers(2, 20)))
    fault = draw(st.sampled_from(["res_tiny", "res_bad", "short", "huge", "values", "origin", "frame"]))
    if fault == "res_tiny":
        msg.info.resolution = draw(st.sampled_from([1e-4, 1e-5, 1e-7]))
    elif fault == "res_bad":
        msg.info.resolution = draw(NON_FINITE | st.sampled_from([0.0, -0.05]))
    elif fault == "short":
        msg.data = list(msg.data)[: draw(st.integers(0, len(msg.data) - 1))]
    elif fault == "huge":
        msg.info.width = draw(st.integers(10**5, 2**32 - 1))
        msg.info.height = draw(st.integers(10**5, 2**32 - 1))
    elif fault == "values":
        data = list(msg.data)
        data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(-128, -2) | st.integers(101, 127))
        msg.data = data
    elif fault == "origin":
        setattr(msg.info.origin.position, draw(st.sampled_from("xy")), draw(NON_FINITE))
    else:
        msg.header.frame_id = draw(st.sampled_from(["odom", "world"]))
    return msg


@st.composite
def any_grids(draw) -> OccupancyGrid:
    msg = OccupancyGrid()
    msg.header.frame_id = draw(st.sampled_from(["map", "", "odom"]))
    msg.info.width = draw(st.integers(0, 30) | st.integers(0, 2**32 - 1))
    msg.info.height = draw(st.integers(0, 30) | st.integers(0, 2**32 - 1))
    msg.info.resolution = draw(st.floats(width=32, allow_nan=True, allow_infinity=True))
    o = msg.info.origin
    o.position.x, o.position.y = draw(ANY_FLOAT), draw(ANY_FLOAT)
    o.orientation.z, o.orientation.w = draw(ANY_FLOAT), draw(ANY_FLOAT)
    msg.data = draw(st.lists(st.integers(-128, 127), max_size=900))
    return msg


# ----------------------------------------------------------------------------- sim commands
def footstep_marker(i: int, side: str, x: float, y: float) -> Marker:
    m = Marker(ns=side, id=i, type=Marker.CUBE, action=Marker.ADD)
    m.header.frame_id = "map"
    m.pose = pose2d_to_pose(Pose2D(x, y, 0.0))
    return m


@st.composite
def bad_footsteps(draw, max_footsteps: int) -> MarkerArray:
    """A /footsteps plan broken in one way, or longer than ``max_footsteps``."""
    steps = [footstep_marker(i, "left" if i % 2 else "right", 0.04 * i, 0.04 if i % 2 else -0.04)
             for i in range(4)]
    fault = draw(st.sampled_from(["ns", "type", "nan", "dup", "long"]))
    if fault == "ns":
        steps[draw(st.integers(0, 3))].ns = draw(st.sampled_from(["", "middle", "faces"]))
    elif fault == "type":
        steps[draw(st.integers(0, 3))].type = draw(st.sampled_from([Marker.SPHERE, Marker.LINE_STRIP, 99]))
    elif fault == "nan":
        setattr(steps[draw(st.integers(0, 3))].pose.position, draw(st.sampled_from("xy")), draw(NON_FINITE))
    elif fault == "dup":
        steps[1].id = steps[0].id
    else:
        n = draw(st.integers(max_footsteps + 1, 3 * max_footsteps))
        steps = [footstep_marker(i, "left" if i % 2 else "right", 0.0, 0.0) for i in range(n)]
    return MarkerArray(markers=[Marker(action=Marker.DELETEALL), *steps])


@st.composite
def any_footsteps(draw) -> MarkerArray:
    markers = []
    for _ in range(draw(st.integers(0, 6))):
        m = Marker(ns=draw(st.sampled_from(["left", "right", "x"])), id=draw(st.integers(-3, 10)),
                   type=draw(st.sampled_from([Marker.CUBE, Marker.SPHERE])),
                   action=draw(st.sampled_from([Marker.ADD, Marker.DELETE, Marker.DELETEALL])))
        m.pose.position.x, m.pose.position.y = draw(ANY_FLOAT), draw(ANY_FLOAT)
        m.pose.orientation.z, m.pose.orientation.w = draw(ANY_FLOAT), draw(ANY_FLOAT)
        markers.append(m)
    return MarkerArray(markers=markers)


def trajectory(names: list[str], points: list[list[float]], dt_s: float = 0.5) -> JointTrajectory:
    msg = JointTrajectory(joint_names=names)
    for k, values in enumerate(points):
        t = dt_s * (k + 1)
        msg.points.append(JointTrajectoryPoint(
            positions=[float(v) for v in values],
            time_from_start=Duration(sec=int(t), nanosec=int((t % 1) * 1e9))))
    return msg


@st.composite
def bad_joint_commands(draw, arm: str, leg: str, max_points: int) -> JointTrajectory:
    fault = draw(st.sampled_from(["unknown", "leg", "nan", "size", "empty", "back", "long", "repeat"]))
    if fault == "unknown":
        return trajectory([draw(st.sampled_from(["no_such_joint", "", "l_sole"]))], [[0.1]])
    if fault == "leg":
        return trajectory([leg], [[0.1]])
    if fault == "nan":
        return trajectory([arm], [[draw(NON_FINITE)]])
    if fault == "size":
        return trajectory([arm], [[0.1, 0.2]])
    if fault == "empty":
        return trajectory([arm], [])
    if fault == "repeat":
        return trajectory([arm, arm], [[0.1, 0.1]])
    if fault == "back":
        msg = trajectory([arm], [[0.1], [0.2]])
        msg.points[1].time_from_start = Duration(sec=0, nanosec=1000)
        return msg
    n = draw(st.integers(max_points + 1, 3 * max_points))
    return trajectory([arm], [[0.0]] * n, dt_s=0.01)


@st.composite
def any_joint_commands(draw, names: list[str]) -> JointTrajectory:
    joints = draw(st.lists(st.sampled_from([*names, "junk"]), max_size=4))
    msg = JointTrajectory(joint_names=joints)
    for _ in range(draw(st.integers(0, 4))):
        msg.points.append(JointTrajectoryPoint(
            positions=draw(st.lists(ANY_FLOAT, max_size=5)),
            time_from_start=Duration(sec=draw(st.integers(0, 5)), nanosec=draw(st.integers(0, 999_999_999)))))
    return msg
