"""The node runner, diagnostics and the Foxglove bridge, as processes and in-process."""

from __future__ import annotations

import signal
import socket
import sys

import pytest

from tests.helpers import foxglove_message, free_port, spin_until, wait_for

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


def _raw_batch_pair(ros_context, max_batch: int):
    """A node with a RawBatch over /batch_a (String) and /batch_b (Int32), the publishers'
    node, and what each callback got (in order)."""
    import rclpy
    from std_msgs.msg import Int32, String

    from ntuhr_bringup.runtime import QOS_STREAM, RawBatch

    node = rclpy.create_node("batched", context=ros_context)
    io = rclpy.create_node("batch_io", context=ros_context)
    got: dict[str, list[bytes]] = {"a": [], "b": []}
    batch = RawBatch(node, max_batch=max_batch)
    batch.add(String, "/batch_a", got["a"].append, QOS_STREAM)
    batch.add(Int32, "/batch_b", got["b"].append, QOS_STREAM)
    pubs = {"a": io.create_publisher(String, "/batch_a", QOS_STREAM), "b": io.create_publisher(Int32, "/batch_b", QOS_STREAM)}
    wait_for(lambda: all(p.get_subscription_count() == 1 for p in pubs.values()), 20, "the batch's subscriptions")
    return node, io, batch, got, pubs


def test_raw_batch_serves_every_waiting_message_of_each_topic_once_and_in_order(ros_context):
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Int32, String

    node, io, batch, got, pubs = _raw_batch_pair(ros_context, max_batch=64)
    for i in range(5):
        pubs["a"].publish(String(data=f"m{i}"))
        pubs["b"].publish(Int32(data=i))
    # the batch's own takes, without the executor: every message of both topics
    wait_for(lambda: batch.serve() >= 0 and len(got["a"]) + len(got["b"]) == 10, 20, "10 messages taken")
    assert [deserialize_message(d, String).data for d in got["a"]] == [f"m{i}" for i in range(5)]
    assert [deserialize_message(d, Int32).data for d in got["b"]] == list(range(5))
    assert batch.taken == 10
    # then through the executor: one callback, and the batch serves the rest of the burst
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    for i in range(5, 8):
        pubs["a"].publish(String(data=f"m{i}"))
        pubs["b"].publish(Int32(data=i))
    spin_until(ex, lambda: len(got["a"]) + len(got["b"]) == 16, 20, "6 more messages")
    for _ in range(5):  # nothing is served twice: the executor finds the batch's takes gone
        ex.spin_once(timeout_sec=0.02)
    assert [deserialize_message(d, String).data for d in got["a"]] == [f"m{i}" for i in range(8)]
    assert [deserialize_message(d, Int32).data for d in got["b"]] == list(range(8))
    ex.shutdown()
    node.destroy_node()
    io.destroy_node()


def test_raw_batch_serves_at_most_max_batch_per_call(ros_context):
    from std_msgs.msg import Int32, String

    node, io, batch, got, pubs = _raw_batch_pair(ros_context, max_batch=3)
    for i in range(10):
        pubs["a"].publish(String(data=f"m{i}"))
        pubs["b"].publish(Int32(data=i))
    served: list[int] = []
    wait_for(lambda: served.append(batch.serve()) is None and len(got["a"]) + len(got["b"]) == 20, 20,
             "20 messages taken")
    assert max(served) <= 3 and sum(served) == 20 and len([n for n in served if n]) >= 7
    node.destroy_node()
    io.destroy_node()


def test_raw_batch_refuses_an_empty_batch_size(ros_context):
    import rclpy

    from ntuhr_bringup.runtime import RawBatch

    node = rclpy.create_node("batched_bad", context=ros_context)
    with pytest.raises(ValueError, match="max_batch 0 must be at least 1"):
        RawBatch(node, max_batch=0)
    node.destroy_node()
