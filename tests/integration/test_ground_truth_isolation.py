"""Ground truth is for scoring only: while the whole default bringup runs, the simulation
publishes /ground_truth/odom and no node of the stack subscribes to it; /odom comes from the
state estimator and is what the mapper and the planner read; the transform tree is served."""

from __future__ import annotations

import sys
import threading
import time

import pytest

from tests.helpers import spin_until

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(300)]

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]
STACK = ("ntuhr_sim", "ntuhr_state", "ntuhr_stereo", "ntuhr_mapping", "ntuhr_planner", "ntuhr_faces")


def test_no_node_of_the_stack_reads_the_ground_truth(processes, process_env, ros_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    from ntuhr_bringup.runtime import QOS_LATCHED

    proc = processes.start(NTUHR + ["bringup", "--duration", "200"], process_env)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x.rstrip()) for x in proc.stdout], daemon=True).start()
    deadline = time.monotonic() + 150
    while not any("6/6 nodes up" in x for x in lines):
        assert proc.poll() is None, "\n".join(lines[-40:])
        assert time.monotonic() < deadline, "bringup did not come up:\n" + "\n".join(lines[-40:])
        time.sleep(0.2)
    node = rclpy.create_node("graph_inspector", context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    try:
        urdf: list[str] = []
        node.create_subscription(String, "/robot_description", lambda m: urdf.append(m.data), QOS_LATCHED)
        names = lambda: {n for n, _ in node.get_node_names_and_namespaces()}  # noqa: E731
        spin_until(ex, lambda: set(STACK) <= names() and node.get_publishers_info_by_topic("/ground_truth/odom")
                   and node.get_publishers_info_by_topic("/odom"), 60, "the stack on the graph")
        spin_until(ex, lambda: bool(urdf), 30, "/robot_description (latched)")
        assert urdf[0].startswith("<?xml") or "<robot" in urdf[0]
        truth_readers = [i.node_name for i in node.get_subscriptions_info_by_topic("/ground_truth/odom")]
        assert truth_readers == [], f"{truth_readers} subscribe to the ground truth"
        for name in STACK:  # every subscription of every node, by name
            topics = {t for t, _ in node.get_subscriber_names_and_types_by_node(name, "/")}
            assert "/ground_truth/odom" not in topics, name
        assert [i.node_name for i in node.get_publishers_info_by_topic("/ground_truth/odom")] == ["ntuhr_sim"]
        assert [i.node_name for i in node.get_publishers_info_by_topic("/odom")] == ["ntuhr_state"]
        # a node's endpoints are discovered after its name: wait for the readers, then check
        readers = lambda: {i.node_name for i in node.get_subscriptions_info_by_topic("/odom")}  # noqa: E731
        spin_until(ex, lambda: {"ntuhr_mapping", "ntuhr_planner"} <= readers(), 30, "the /odom readers")
        sensors = lambda: {t: {i.node_name for i in node.get_subscriptions_info_by_topic(t)}  # noqa: E731
                           for t in ("/imu", "/joint_states", "/l_sole/wrench", "/r_sole/wrench")}
        spin_until(ex, lambda: all("ntuhr_state" in v for v in sensors().values()), 30, "the estimator's senses")
        try:
            import tf2_msgs.msg  # noqa: F401 - generated at install time
        except ImportError:
            return
        tf = {t: [i.node_name for i in node.get_publishers_info_by_topic(t)] for t in ("/tf", "/tf_static")}
        assert tf == {"/tf": ["ntuhr_state"], "/tf_static": ["ntuhr_state"]}
    finally:
        ex.shutdown()
        node.destroy_node()
