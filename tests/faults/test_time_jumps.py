"""Time going backwards (the simulation restarted by bringup, ``bag play --loop``): each node
notices, drops the state of the old time line, says so on /diagnostics and keeps serving."""

from __future__ import annotations

import numpy as np
import pytest

from ntuhr_bringup.conversions import array_to_image, ns_to_stamp
from ntuhr_common.types import Pose2D
from tests.faults import messages as m
from tests.faults.harness import callback
from tests.helpers import NodeHarness, parameter_overrides, wait_for

pytestmark = [pytest.mark.faults, pytest.mark.node]

S = 1_000_000_000  # ns per s


def test_stereo_node_pairs_again_after_time_jumps_back(ros_context) -> None:
    from ntuhr_vision.stereo_node import StereoNode
    from ntuhr_vision.synthetic import step_pair

    node = StereoNode(context=ros_context, parameter_overrides=parameter_overrides({"num_disparities": 16}))
    try:
        for side in ("left", "right"):
            callback(node, f"/stereo/{side}/camera_info")(m.good_camera_info(side, 80, 60, fx=70.0))
        on_left, on_right = callback(node, "/stereo/left/image_raw"), callback(node, "/stereo/right/image_raw")
        pair = step_pair(4.0, 8.0, size=(80, 60), rng=np.random.default_rng(0))

        def send(ns: int) -> None:
            on_left(array_to_image(pair.left, "rgb8", stamp=ns_to_stamp(ns), frame_id="f"))
            on_right(array_to_image(pair.right, "rgb8", stamp=ns_to_stamp(ns), frame_id="f"))

        send(100 * S)
        wait_for(lambda: node.processed == 1, 30.0, "the first pair")
        send(1 * S)  # the simulation restarted: dropped for good before
        wait_for(lambda: node.processed == 2, 30.0, "a pair of the new time line")
        assert node.diag.counter("time_jumps") == 1
        send(S - S // 10)  # 0.1 s back: a late frame, not a new time line
        assert node.diag.counter("stale_frames") == 2 and node.diag.counter("time_jumps") == 1  # both images
        send(2 * S)
        wait_for(lambda: node.processed == 3, 30.0, "the next pair")
    finally:
        node.destroy_node()


def test_planner_withdraws_its_plan_and_plans_again_after_time_jumps_back(ros_context) -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    from ntuhr_bringup.conversions import markers_to_footsteps
    from ntuhr_planning.planner_node import PlannerNode

    node = PlannerNode(context=ros_context)
    h = NodeHarness(ros_context, node, "planner_jump_io", threads=1)
    try:
        steps: list = []
        # latched like the publisher, but deep: the withdrawal and the new plan come within
        # milliseconds, and a depth-1 reader may keep only the newest of them
        deep = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        h.io.create_subscription(MarkerArray, "/footsteps", steps.append, deep)
        # matched before the first plan: a reader matched later is sent the plan again
        h.spin_until(lambda: node.steps_pub.get_subscription_count() > 0, 10.0, "the /footsteps reader")
        on_map, on_odom, on_goal = (callback(node, t) for t in ("/map", "/odom", "/goal_pose"))
        on_map(m.good_grid(60))
        on_odom(m.good_odometry(Pose2D(0.5, 1.5, 0.0), ns=100 * S))
        on_goal(m.good_goal(2.5, 1.5))
        h.spin_until(lambda: len(steps) == 1, 30.0, "the first plan")
        on_odom(m.good_odometry(Pose2D(0.5, 1.5, 0.0), ns=1 * S))  # the plan kept before
        h.spin_until(lambda: len(steps) == 3, 30.0, "the plan withdrawn, then a new one")
        assert markers_to_footsteps(steps[1]) == [] and len(markers_to_footsteps(steps[2])) > 2
        assert node.diag.counter("time_jumps") == 1
        on_odom(m.good_odometry(Pose2D(0.5, 1.5, 0.0), ns=S - S // 10))  # a late message only
        assert node.diag.counter("time_jumps") == 1
    finally:
        h.close()


def test_mapping_node_resets_its_odometry_on_a_jump_back(ros_context) -> None:
    from ntuhr_vision.mapping_node import MappingNode

    node = MappingNode(context=ros_context)
    try:
        on_odom = callback(node, "/odom")
        for t in (98, 99, 100):
            on_odom(m.good_odometry(Pose2D(1.0, 0.0, 0.0), ns=t * S, z=0.2))
        on_odom(m.good_odometry(Pose2D(0.0, 0.0, 0.0), ns=1 * S, z=0.2))
        assert len(node._odom) == 1 and node.diag.counter("time_jumps") == 1
        assert "time jumped back" in node.diag.message
    finally:
        node.destroy_node()
