"""Mapping node in-process: /depth + /odom in, /map (transient local) out."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image

from ntuhr_bringup.conversions import (
    array_to_image,
    ns_to_stamp,
    occupancy_grid_to_map,
    pose2d_to_pose,
)
from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED, QOS_SENSOR
from ntuhr_common.types import Pose2D
from ntuhr_vision.depth import StereoCamera
from ntuhr_vision.mapping import CameraMount
from ntuhr_vision.mapping_node import MappingNode
from ntuhr_vision.synthetic import raycast_depth
from tests.helpers import spin_until

pytestmark = pytest.mark.node

CAM = StereoCamera()
MOUNT = CameraMount()  # the node's defaults


def odom(pose: Pose2D, ns: int) -> Odometry:
    m = Odometry()
    m.header.stamp = ns_to_stamp(ns)
    m.header.frame_id = "odom"
    m.child_frame_id = "base_link"
    m.pose.pose = pose2d_to_pose(pose, z=MOUNT.base_height_m)  # base_link in the walking stance
    return m


def odom_from_matrix(T: np.ndarray, ns: int) -> Odometry:
    from ntuhr_common.geometry import matrix_to_quaternion

    m = Odometry()
    m.header.stamp = ns_to_stamp(ns)
    m.header.frame_id = "odom"
    m.child_frame_id = "base_link"
    p, o = m.pose.pose.position, m.pose.pose.orientation
    p.x, p.y, p.z = (float(v) for v in T[:3, 3])
    o.x, o.y, o.z, o.w = (float(v) for v in matrix_to_quaternion(T[:3, :3]))
    return m


def test_depth_and_odom_make_a_latched_map(ros_context) -> None:
    node = MappingNode(context=ros_context, parameter_overrides=[
        Parameter("use_default_camera_info", value=True), Parameter("publish_rate_hz", value=10.0)])
    io = Node("mapping_test_io", context=ros_context)
    ex = MultiThreadedExecutor(num_threads=2, context=ros_context)
    ex.add_node(node)
    ex.add_node(io)
    try:
        pub_depth = io.create_publisher(Image, "/depth", QOS_SENSOR)
        pub_odom = io.create_publisher(Odometry, "/odom", QOS_DEFAULT)
        spin_until(ex, lambda: pub_depth.get_subscription_count() and pub_odom.get_subscription_count(),
                   10.0, "discovery")
        base = Pose2D(0.3, 0.2, math.pi / 4)
        box = (0.9, 1.1, 0.8, 1.0, 0.2)  # ahead-left of the robot, along its heading
        depth = raycast_depth(CAM, MOUNT, base, [box])
        for i in range(3):
            ns = (i + 1) * 1_000_000_000
            pub_odom.publish(odom(base, ns - 20_000_000))
            spin_until(ex, lambda i=i: len(node._odom) > i, 5.0, "odometry")
            pub_depth.publish(array_to_image(depth, "32FC1", stamp=ns_to_stamp(ns)))
            spin_until(ex, lambda i=i: node.integrated > i, 10.0, "integration")

        # a late subscriber still gets the map (transient local)
        maps: list[OccupancyGrid] = []
        io.create_subscription(OccupancyGrid, "/map", maps.append, QOS_LATCHED)
        spin_until(ex, lambda: bool(maps), 10.0, "/map")
        m = occupancy_grid_to_map(maps[-1])
        assert m.frame_id == "map" and m.resolution == pytest.approx(0.02)
        assert m.data[m.world_to_cell(0.91, 0.9)] == 100  # the box face toward the robot
        assert m.data[m.world_to_cell(0.7, 0.6)] == 0  # the floor between
        assert m.data[m.world_to_cell(-1.0, -1.0)] == -1  # behind the robot
        # odometry far from the depth stamp: reported, not integrated
        pub_depth.publish(array_to_image(depth, "32FC1", stamp=ns_to_stamp(60_000_000_000)))
        spin_until(ex, lambda: node.diag.counter("unplaced_frames") >= 1, 5.0, "odometry tolerance")
        assert "nearest odometry" in node.diag.message and node.integrated == 3
        assert node.diag.counter("bad_input") == 0  # a frame the map cannot place is not malformed
        # a wrong encoding
        pub_depth.publish(array_to_image(np.zeros((4, 4), np.uint16), "16UC1", stamp=ns_to_stamp(3_000_000_000)))
        spin_until(ex, lambda: node.diag.counter("bad_input") >= 1, 5.0, "encoding check")
        assert "32FC1" in node.diag.message
        # odometry with no rotation in it (a zero quaternion): refused, the history kept
        bad = odom(base, 4_000_000_000)
        bad.pose.pose.orientation.z = bad.pose.pose.orientation.w = 0.0
        kept = len(node._odom)
        pub_odom.publish(bad)
        spin_until(ex, lambda: node.diag.counter("bad_input") >= 2, 5.0, "odometry check")
        assert "quaternion" in node.diag.message and len(node._odom) == kept
    finally:
        ex.shutdown()
        node.destroy_node()
        io.destroy_node()


def test_stereo_and_mapping_nodes_chain_on_simulated_images(ros_context) -> None:
    """Simulated head pair + camera_info + odometry -> stereo node -> /depth -> mapping node
    -> /map with the box in it: the two nodes' contract, end to end."""
    from sensor_msgs.msg import CameraInfo

    from ntuhr_description.sim import Simulation
    from ntuhr_description.world import Box
    from ntuhr_vision.stereo_node import StereoNode

    with Simulation() as sim:
        sim.add_box(Box((0.85, 0.0, 0.1), (0.2, 0.3, 0.2)))
        sim.reset_pose(0.0, 0.0, 0.0)
        left, right = sim.render_stereo()
        info = sim.camera_info()
        base_T = sim.base_pose()  # the odometry the sim would publish: the pelvis's true pose
    stereo = StereoNode(context=ros_context)
    mapping = MappingNode(context=ros_context, parameter_overrides=[Parameter("publish_rate_hz", value=10.0)])
    io = Node("chain_test_io", context=ros_context)
    ex = MultiThreadedExecutor(num_threads=3, context=ros_context)
    for n in (stereo, mapping, io):
        ex.add_node(n)
    try:
        pub_img = {s: io.create_publisher(Image, f"/stereo/{s}/image_raw", QOS_SENSOR) for s in ("left", "right")}
        pub_info = {s: io.create_publisher(CameraInfo, f"/stereo/{s}/camera_info", QOS_SENSOR)
                    for s in ("left", "right")}
        pub_odom = io.create_publisher(Odometry, "/odom", QOS_DEFAULT)
        maps: list[OccupancyGrid] = []
        io.create_subscription(OccupancyGrid, "/map", maps.append, QOS_LATCHED)
        everything = [*pub_img.values(), *pub_info.values(), pub_odom]
        spin_until(ex, lambda: all(p.get_subscription_count() > 0 for p in everything), 10.0, "discovery")
        for k in range(2):
            ns = (k + 1) * 1_000_000_000
            stamp = ns_to_stamp(ns)
            pub_odom.publish(odom_from_matrix(base_T, ns))
            for side in ("left", "right"):
                msg = CameraInfo()
                msg.header.stamp = stamp
                msg.header.frame_id = f"{side}_camera_optical_frame"
                msg.width, msg.height = info.width, info.height
                msg.distortion_model = "plumb_bob"
                msg.d = [0.0] * 5
                msg.k = [float(v) for v in info.K.ravel()]
                msg.r = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
                msg.p = [float(v) for v in (info.P_left if side == "left" else info.P_right).ravel()]
                pub_info[side].publish(msg)
            spin_until(ex, lambda: stereo._infos["right"] is not None and mapping._camera is not None,
                       5.0, "camera_info")
            for side, img in (("left", left), ("right", right)):
                pub_img[side].publish(array_to_image(img, "rgb8", stamp=stamp, frame_id=f"{side}_camera_optical_frame"))
            spin_until(ex, lambda k=k: mapping.integrated > k, 20.0, "a depth image integrated")
        seen = len(maps)
        spin_until(ex, lambda: len(maps) > seen, 10.0, "a /map published after both frames")
        m = occupancy_grid_to_map(maps[-1])
        face = [m.data[m.world_to_cell(0.75 + 0.02 * i, y)] for i in range(3) for y in (-0.1, 0.0, 0.1)]
        assert max(face) == 100  # the box's front face
        assert m.data[m.world_to_cell(0.5, 0.0)] == 0  # the floor before it
        assert m.data[m.world_to_cell(1.3, 0.0)] == -1  # the floor it hides
    finally:
        ex.shutdown()
        for n in (stereo, mapping, io):
            n.destroy_node()
