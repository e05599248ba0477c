"""Bag replay: a bag with /map, /odom and /goal_pose drives the planner node; the /footsteps
it answers with are recorded to a second bag, read back and checked against the invariants."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

pytestmark = pytest.mark.replay

import rclpy  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import OccupancyGrid, Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from ntuhr_bringup.bags import BagWriter, TopicQos, read_messages  # noqa: E402
from ntuhr_bringup.conversions import (  # noqa: E402
    map_to_occupancy_grid,
    markers_to_footsteps,
    pose2d_to_pose,
    pose2d_to_pose_stamped,
)
from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED  # noqa: E402
from ntuhr_common.types import Pose2D  # noqa: E402
from ntuhr_description.feet import FootstepLimits  # noqa: E402
from ntuhr_planning.grid import ConfigurationSpace  # noqa: E402
from ntuhr_planning.planner_node import PlannerNode  # noqa: E402
from ntuhr_planning.synthetic import bug_trap  # noqa: E402
from tests.helpers import assert_walkable_footsteps, spin_until  # noqa: E402

TYPES = {
    "/map": (OccupancyGrid, "nav_msgs/msg/OccupancyGrid"),
    "/odom": (Odometry, "nav_msgs/msg/Odometry"),
    "/goal_pose": (PoseStamped, "geometry_msgs/msg/PoseStamped"),
}


def write_input_bag(path: Path, omap, start: Pose2D, goals: list[Pose2D]) -> None:
    with BagWriter(path) as w:
        w.write("/map", TYPES["/map"][1], 0, serialize_message(map_to_occupancy_grid(omap)), qos=TopicQos(transient_local=True, depth=1))
        odom = Odometry()
        odom.header.frame_id = "odom"
        odom.pose.pose = pose2d_to_pose(start)
        for i in range(5):  # the robot stands at the start
            w.write("/odom", TYPES["/odom"][1], 100_000_000 * (i + 1), serialize_message(odom))
        for k, g in enumerate(goals):
            t_goal = 1_000_000_000 * (k + 1)
            w.write("/goal_pose", TYPES["/goal_pose"][1], t_goal, serialize_message(pose2d_to_pose_stamped(g, "map")))
            for i in range(1, 16):  # and goes on standing (the planner replans from a still robot)
                w.write("/odom", TYPES["/odom"][1], t_goal + 20_000_000 * i, serialize_message(odom))


def test_bag_in_footsteps_out(ros_context, tmp_path: Path) -> None:
    omap, start, goal = bug_trap(size_m=4.0, cavity_m=1.5, opening_m=0.6)
    goals = [goal, Pose2D(0.6, 3.3, -math.pi / 2)]
    in_bag, out_bag = tmp_path / "in", tmp_path / "out"
    write_input_bag(in_bag, omap, start, goals)

    node = PlannerNode(context=ros_context, parameter_overrides=[rclpy.parameter.Parameter("time_limit_s", value=20.0)])
    io = rclpy.create_node("replay_io", context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(io)
    pubs = {t: io.create_publisher(cls, t, QOS_LATCHED if t == "/map" else QOS_DEFAULT) for t, (cls, _) in TYPES.items()}
    received: list[tuple[int, bytes]] = []
    io.create_subscription(
        MarkerArray, "/footsteps",
        # plans only: a stop (an empty /footsteps before a replan) is not an answer to a goal
        lambda raw: received.append((io.get_clock().now().nanoseconds, raw))
        if markers_to_footsteps(deserialize_message(raw, MarkerArray)) else None,
        QOS_LATCHED, raw=True,
    )
    try:
        spin_until(ex, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 10, "discovery")
        n_goals = 0
        for msg in read_messages(in_bag):
            cls, _ = TYPES[msg.topic]
            if msg.topic == "/goal_pose" and n_goals:
                # replay pace: the next goal once the previous one has been answered
                spin_until(ex, lambda n=n_goals: len(received) >= n, 30, f"/footsteps for goal {n_goals}")
            pubs[msg.topic].publish(deserialize_message(msg.data, cls))
            n_goals += msg.topic == "/goal_pose"
            ex.spin_once(timeout_sec=0.01)
        spin_until(ex, lambda: len(received) >= n_goals, 30, f"/footsteps for goal {n_goals}")
        with BagWriter(out_bag) as w:
            for t_ns, raw in received:
                w.write("/footsteps", "visualization_msgs/msg/MarkerArray", t_ns, raw, qos=TopicQos(transient_local=True, depth=1))
    finally:
        ex.shutdown()
        node.destroy_node()
        io.destroy_node()

    out = [deserialize_message(m.data, MarkerArray) for m in read_messages(out_bag, ["/footsteps"])]
    assert len(out) == len(goals)
    cs = ConfigurationSpace(omap)
    lim = FootstepLimits()
    for msg, g in zip(out, goals, strict=True):
        steps = markers_to_footsteps(msg)
        assert_walkable_footsteps(steps, cs, g, lim)
        a = steps[-2]
        assert abs(math.remainder(a.yaw - g.yaw, 2 * math.pi)) < 1e-6
        # the first step starts beside the robot: within one step of the start's stance
        first = steps[0]
        assert math.hypot(first.x - start.x, first.y - start.y) <= lim.step_max2_m + lim.foot_separation_m / 2 + 1e-6
