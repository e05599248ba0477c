"""Hypothesis-generated messages of every subscribed type into every node, in process.

Each node gets, per topic, messages broken in one way (each must be refused by the node's
own checks: counted in ``rejected_messages``, with a reason that is not the guard's
catch-all), then messages with arbitrary fields (it must merely survive them), and finally
a good message over DDS that it must still serve.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import CameraInfo, Image
from visualization_msgs.msg import MarkerArray

from ntuhr_bringup.conversions import array_to_image, ns_to_stamp
from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED, QOS_SENSOR
from ntuhr_common.types import Pose2D
from tests.faults import messages as m
from tests.faults.harness import assert_no_internal_error, assert_refused, callback, rejected
from tests.helpers import NodeHarness, parameter_overrides

pytestmark = [pytest.mark.faults, pytest.mark.node]

N = 30  # examples per strategy: enough to hit every fault kind, fast on two loaded cores


def fuzz(node, topic: str, bad=None, anything=None) -> None:
    """Feed ``bad`` examples (each must be refused) and ``anything`` examples (survived)."""
    cb = callback(node, topic)
    if bad is not None:
        @settings(max_examples=N)
        @given(bad)
        def refuse(msg) -> None:
            before = rejected(node)
            cb(msg)
            assert_refused(node, before, topic)

        refuse()
    if anything is not None:
        @settings(max_examples=N)
        @given(anything)
        def survive(msg) -> None:
            cb(msg)
            assert_no_internal_error(node)

        survive()


def test_mapping_node(ros_context) -> None:
    from ntuhr_vision.mapping_node import MappingNode

    node = MappingNode(context=ros_context, parameter_overrides=parameter_overrides({"publish_rate_hz": 10.0}))
    h = NodeHarness(ros_context, node, "mapping_fault_io")
    try:
        fuzz(node, "/stereo/left/camera_info", m.bad_camera_infos(), m.any_camera_infos())
        fuzz(node, "/odom", m.bad_odometry(), m.any_odometry())
        fuzz(node, "/depth", m.bad_images("32FC1"), m.any_images())
        assert node.integrated == 0
        pubs = {t: h.io.create_publisher(k, t, q) for t, k, q in (
            ("/stereo/left/camera_info", CameraInfo, QOS_SENSOR), ("/odom", Odometry, QOS_DEFAULT),
            ("/depth", Image, QOS_SENSOR))}
        h.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 10.0, "discovery")
        pubs["/stereo/left/camera_info"].publish(m.good_camera_info())
        h.spin_until(lambda: node._camera is not None and node._camera.fx == pytest.approx(277.13), 10.0,
                     "a good camera_info")
        pubs["/odom"].publish(m.good_odometry(Pose2D(0.0, 0.0, 0.0), ns=5_000_000_000, z=0.2))
        h.spin_until(lambda: 5_000_000_000 in node._odom._stamps, 10.0, "a good /odom")
        pubs["/depth"].publish(m.good_image(320, 240, "32FC1", ns=5_000_000_000))
        h.spin_until(lambda: node.integrated == 1, 10.0, "a good /depth integrated")
    finally:
        h.close()


def test_stereo_node(ros_context) -> None:
    from stereo_msgs.msg import DisparityImage

    from ntuhr_vision.stereo_node import StereoNode
    from ntuhr_vision.synthetic import step_pair

    node = StereoNode(context=ros_context, parameter_overrides=parameter_overrides({"num_disparities": 16}))
    h = NodeHarness(ros_context, node, "stereo_fault_io")
    try:
        for side in ("left", "right"):
            fuzz(node, f"/stereo/{side}/camera_info", m.bad_camera_infos(side), m.any_camera_infos())
            fuzz(node, f"/stereo/{side}/image_raw", m.bad_images("rgb8"), m.any_images())
        out: list = []
        h.io.create_subscription(DisparityImage, "/disparity", out.append, QOS_SENSOR)
        pubs = {(s, k): h.io.create_publisher(t, f"/stereo/{s}/{k}", QOS_SENSOR)
                for s in ("left", "right") for k, t in (("image_raw", Image), ("camera_info", CameraInfo))}
        h.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 10.0, "discovery")
        for side in ("left", "right"):
            pubs[(side, "camera_info")].publish(m.good_camera_info(side, 80, 60, fx=70.0))
        h.spin_until(lambda: all(i is not None and i.width == 80 for i in node._infos.values()), 10.0,
                     "good camera_infos")
        pair = step_pair(4.0, 8.0, size=(80, 60), rng=np.random.default_rng(0))
        stamp = ns_to_stamp(7_000_000_000)
        for side, img in (("left", pair.left), ("right", pair.right)):
            pubs[(side, "image_raw")].publish(array_to_image(img, "rgb8", stamp=stamp, frame_id="f"))
        h.spin_until(lambda: any(d.header.stamp == stamp for d in out), 30.0, "/disparity of a good pair")
    finally:
        h.close()


def test_planner_node(ros_context) -> None:
    from geometry_msgs.msg import PoseStamped

    from ntuhr_planning.planner_node import PlannerNode

    node = PlannerNode(context=ros_context, parameter_overrides=parameter_overrides({"time_limit_s": 5.0}))
    h = NodeHarness(ros_context, node, "planner_fault_io", threads=1)
    try:
        fuzz(node, "/map", m.bad_grids(), m.any_grids())
        fuzz(node, "/odom", m.bad_odometry(), m.any_odometry())
        fuzz(node, "/goal_pose", m.bad_goals())
        steps: list = []
        h.io.create_subscription(MarkerArray, "/footsteps", steps.append, QOS_LATCHED)
        map_pub = h.io.create_publisher(OccupancyGrid, "/map", QOS_LATCHED)
        odom_pub = h.io.create_publisher(Odometry, "/odom", QOS_DEFAULT)
        goal_pub = h.io.create_publisher(PoseStamped, "/goal_pose", QOS_DEFAULT)
        h.spin_until(lambda: all(p.get_subscription_count() for p in (map_pub, odom_pub, goal_pub)), 10.0,
                     "discovery")
        map_pub.publish(m.good_grid(40))
        h.spin_until(lambda: node._map is not None and node._map.width == 40 and node._map.resolution == pytest.approx(0.05),
                     10.0, "a good /map")
        odom_pub.publish(m.good_odometry(Pose2D(0.5, 1.0, 0.0)))
        h.spin_until(lambda: node.state.pose == Pose2D(0.5, 1.0, 0.0), 10.0, "a good /odom")
        goal_pub.publish(m.good_goal(1.5, 1.0))
        h.spin_until(lambda: any(len(s.markers) > 2 for s in steps), 30.0, "/footsteps of a good goal")
    finally:
        h.close()


def test_faces_node(ros_context) -> None:
    from ntuhr_faces.faces_node import FacesNode
    from ntuhr_faces.synthetic import render_blobs

    node = FacesNode(context=ros_context, parameter_overrides=parameter_overrides(
        {"model_path": "none", "publish_image": False, "background_frames": 3}))
    h = NodeHarness(ros_context, node, "faces_fault_io")
    try:
        fuzz(node, "/stereo/left/image_raw", m.bad_images("rgb8"), m.any_images())
        faces: list = []
        h.io.create_subscription(MarkerArray, "/faces", faces.append, QOS_DEFAULT)
        pub = h.io.create_publisher(Image, "/stereo/left/image_raw", QOS_SENSOR)
        h.spin_until(lambda: pub.get_subscription_count() > 0, 10.0, "discovery")
        rng = np.random.default_rng(1)
        for _ in range(5):  # three learn the background (again, at this size), then a face walks in
            n = len(faces)
            pub.publish(array_to_image(render_blobs((120, 160), [(80, 60)], rng), "bgr8", frame_id="f"))
            h.spin_until(lambda n=n: len(faces) > n, 10.0, "/faces of a good frame")
    finally:
        h.close()


@pytest.mark.slow
def test_sim_node(ros_context) -> None:
    from ntuhr_description.sim_node import SimNode

    node = SimNode(context=ros_context, parameter_overrides=parameter_overrides(
        {"real_time": False, "camera_rate_hz": 0.0, "max_footsteps": 20, "max_joint_command_points": 20}))
    h = NodeHarness(ros_context, node, "sim_fault_io")
    try:
        names = sorted(node.sim.model.index)
        leg = sorted(node._legs)[0]
        fuzz(node, "/footsteps", m.bad_footsteps(20), m.any_footsteps())
        fuzz(node, "/joint_commands", m.bad_joint_commands("neck_yaw", leg, 20), m.any_joint_commands(names))
        from trajectory_msgs.msg import JointTrajectory

        pub = h.io.create_publisher(JointTrajectory, "/joint_commands", QOS_DEFAULT)
        h.spin_until(lambda: pub.get_subscription_count() > 0, 10.0, "discovery")
        before = rejected(node)
        pub.publish(m.trajectory(["neck_yaw"], [[0.2]]))
        h.spin_until(lambda: "/joint_commands accepted" in node.diag.message, 10.0, "a good /joint_commands")
        assert rejected(node) == before and not math.isnan(node.sim.time_s)
    finally:
        h.close()
