"""``ntuhr goal --wait-for NODE...`` as a user runs it, against subscribers in this process."""

from __future__ import annotations

import sys

import pytest

pytestmark = pytest.mark.node

import rclpy  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from ntuhr_bringup.conversions import pose_to_pose2d  # noqa: E402
from ntuhr_bringup.runtime import QOS_DEFAULT  # noqa: E402
from tests.helpers import spin_until  # noqa: E402

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]


def _listeners(ctx, names):
    ex = SingleThreadedExecutor(context=ctx)
    got: dict[str, list[PoseStamped]] = {}
    nodes = []
    for name in names:
        node = rclpy.create_node(name, context=ctx)
        got[name] = []
        node.create_subscription(PoseStamped, "/goal_pose", got[name].append, QOS_DEFAULT)
        ex.add_node(node)
        nodes.append(node)
    return ex, nodes, got


def test_goal_waits_for_every_named_node_and_reaches_them_all(ros_context, processes, process_env):
    names = ("ntuhr_planner", "ntuhr_bag_recorder")
    ex, nodes, got = _listeners(ros_context, names)
    proc = processes.start(NTUHR + ["goal", "1.5", "-0.5", "0.25", "--wait-for", *names, "--timeout", "30"], process_env)
    spin_until(ex, lambda: proc.poll() is not None, 60, "ntuhr goal to exit")
    out = proc.stdout.read()
    assert proc.returncode == 0, out
    spin_until(ex, lambda: all(got[n] for n in names), 10, "the goal at both nodes")
    for n in names:
        (msg,) = got[n]
        p = pose_to_pose2d(msg.pose)
        assert (msg.header.frame_id, p.x, p.y, p.yaw) == pytest.approx(("map", 1.5, -0.5, 0.25))
    for node in nodes:
        node.destroy_node()
    ex.shutdown()


def test_goal_names_the_nodes_missing_when_it_gives_up(ros_context, processes, process_env):
    # (the timeout bounds discovery of the planner: a participant can take 1-2 s to be seen)
    ex, nodes, got = _listeners(ros_context, ("ntuhr_planner",))
    proc = processes.start(
        NTUHR + ["goal", "1", "0", "--wait-for", "ntuhr_planner", "ntuhr_bag_recorder", "ntuhr_faces", "--timeout", "8"],
        process_env,
    )
    spin_until(ex, lambda: proc.poll() is not None, 60, "ntuhr goal to give up")
    out = proc.stdout.read()
    assert proc.returncode == 1, out
    (line,) = out.strip().splitlines()
    assert line == "ntuhr goal: error: ntuhr_bag_recorder, ntuhr_faces do not subscribe /goal_pose after 8 s"
    assert got["ntuhr_planner"] == []  # nothing was sent
    for node in nodes:
        node.destroy_node()
    ex.shutdown()
