"""The node runner, diagnostics and the Foxglove bridge, as processes and in-process."""

from __future__ import annotations

import signal
import socket
import sys

import pytest

from tests.helpers import foxglove_message, free_port, spin_until

pytestmark = pytest.mark.node


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_node_runner_exits_0_on_signal(processes, process_env, ros_context, sig):
    import rclpy

    """One signal to a node that is fully up (its /diagnostics carry its pid, its Foxglove
    server accepts connections, the server's threads run) ends it with exit 0. A name on the
    graph is not "up": the node is still being built then."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    port = free_port()
    proc = processes.start([sys.executable, "-m", "ntuhr_bringup.foxglove_bridge", "--port", str(port)], process_env)
    probe = rclpy.create_node("probe", context=ros_context)
    pids: set[str] = set()
    probe.create_subscription(
        DiagnosticArray, "/diagnostics",
        lambda m: pids.update(kv.value for s in m.status if s.name == "foxglove_bridge" for kv in s.values
                              if kv.key == "pid"), 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)

    def accepting() -> bool:
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", port)) == 0

    spin_until(ex, lambda: str(proc.pid) in pids and accepting(), 30, "the bridge's /diagnostics and its port")
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=15)
    assert proc.returncode == 0, out
    ex.shutdown()
    probe.destroy_node()


NODE_SIGNALLED_WHILE_BUILT = """
import os, signal, sys, time
import rclpy
from rclpy.node import Node
from ntuhr_bringup.runtime import run_node

def build():
    node = Node("signalled_while_built")
    os.kill(os.getpid(), signal.SIGINT)
    try:
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:  # Python code: a pending Python signal handler runs here
            sum(range(1000))
    except KeyboardInterrupt:
        print("KeyboardInterrupt while the node was built", flush=True)
        raise
    print("context ok after the signal:", rclpy.ok(), flush=True)
    return node

sys.exit(run_node(build, ["signalled_while_built"]))
"""


def test_a_sigint_after_rclpy_is_up_owes_no_keyboard_interrupt(processes, process_env):
    """Once rclpy is up, SIGINT stops a node only through rclpy's handler (the context is
    shut down, the spin ends): no KeyboardInterrupt is raised on top. One used to be raised
    wherever the main thread was when Python got to it, also inside the clean-up's
    ``signal.signal`` call, and the process then died by SIGINT (-2) instead of exiting 0:
    the Foxglove bridge did so 5 times in 16 when signalled as soon as its name was on the
    graph, on this loaded machine."""
    proc = processes.start([sys.executable, "-c", NODE_SIGNALLED_WHILE_BUILT], process_env)
    out, _ = proc.communicate(timeout=60)
    assert "KeyboardInterrupt" not in out, out
    assert "context ok after the signal: False" in out, out
    assert proc.returncode == 0, out


def test_diagnostics_helper_publishes_levels_and_counters(ros_context):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor

    from ntuhr_bringup.runtime import Diagnostics

    node = rclpy.create_node("diag_test", context=ros_context)
    got: list[DiagnosticArray] = []
    sink = rclpy.create_node("diag_sink", context=ros_context)
    sink.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    ex.add_node(sink)
    diag = Diagnostics(node, "unit_under_test", period_s=0.1)
    diag.count("dropped_frames")
    diag.count("dropped_frames")
    diag.error("goal (9, 9) lies outside the 4x4 map", goal="9,9")
    spin_until(ex, lambda: any(s.level == DiagnosticStatus.ERROR for a in got for s in a.status), 20, "an ERROR status")
    status = [s for a in got for s in a.status if s.level == DiagnosticStatus.ERROR][-1]
    assert status.name == "unit_under_test" and "outside the 4x4 map" in status.message
    values = {kv.key: kv.value for kv in status.values}
    assert values["dropped_frames"] == "2" and values["goal"] == "9,9"
    node.destroy_node()
    sink.destroy_node()


def test_foxglove_bridge_serves_a_topic_on_loopback(ros_context):
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.serialization import deserialize_message

    from ntuhr_bringup.conversions import pose2d_to_pose_stamped
    from ntuhr_bringup.foxglove_bridge import FoxgloveBridge
    from ntuhr_bringup.runtime import QOS_DEFAULT
    from ntuhr_common.types import Pose2D

    port = free_port()
    bridge = FoxgloveBridge(port=port, context=ros_context)
    src = rclpy.create_node("pose_source", context=ros_context)
    pub = src.create_publisher(PoseStamped, "/goal_pose", QOS_DEFAULT)
    ex = MultiThreadedExecutor(context=ros_context)
    ex.add_node(bridge)
    ex.add_node(src)
    spin_until(ex, lambda: "/goal_pose" in bridge._channels and pub.get_subscription_count() > 0, 30, "the channel")
    import threading

    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(lambda: stop.is_set(), True)])
    spinner.start()
    msg = pose2d_to_pose_stamped(Pose2D(1.5, -0.5, 0.25), "map")
    try:
        payload = foxglove_message(port, {"/goal_pose": "geometry_msgs/PoseStamped"}, "/goal_pose",
                                   lambda: pub.publish(msg))
    finally:
        stop.set()
        spinner.join(timeout=5)
    assert deserialize_message(payload, PoseStamped) == msg
    bridge.shutdown()
    bridge.destroy_node()
    src.destroy_node()
