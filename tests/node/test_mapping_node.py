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

from ntuhr_bringup.datatypes import Pose2D
from ntuhr_bringup.ros import (
    QOS_DEFAULT,
    QOS_LATCHED,
    QOS_SENSOR,
    array_to_image,
    ns_to_stamp,
    occupancy_grid_to_map,
    pose2d_to_pose,
)
from ntuhr_vision.depth import StereoCamera
from ntuhr_vision.mapping import CameraMount
from ntuhr_vision.mapping_node import MappingNode
from ntuhr_vision.synthetic import raycast_depth
from tests.helpers import spin_until

pytestmark = pytest.mark.node

CAM = StereoCamera()
MOUNT = CameraMount((0.04, 0.03, 0.42), (0.0, 0.4363, 0.0))


def odom(pose: Pose2D, ns: int) -> Odometry:
    m = Odometry()
    m.header.stamp = ns_to_stamp(ns)
    m.header.frame_id = "odom"
    m.child_frame_id = "base_link"
    m.pose.pose = pose2d_to_pose(pose)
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
            spin_until(ex, lambda i=i: len(node._odom_stamps) > i, 5.0, "odometry")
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
        spin_until(ex, lambda: node.diag.counter("bad_input") >= 1, 5.0, "odometry tolerance")
        assert "nearest odometry" in node.diag.message and node.integrated == 3
        # a wrong encoding
        pub_depth.publish(array_to_image(np.zeros((4, 4), np.uint16), "16UC1", stamp=ns_to_stamp(3_000_000_000)))
        spin_until(ex, lambda: node.diag.counter("bad_input") >= 2, 5.0, "encoding check")
        assert "32FC1" in node.diag.message
    finally:
        ex.shutdown()
        node.destroy_node()
        io.destroy_node()
