"""``ntuhr_state`` in-process: synthetic senses in, /odom, /tf, /tf_static and
/robot_description out; bad messages answered on /diagnostics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_description.robot_model import load_model
from ntuhr_description.state_node import QOS_TF, QOS_TF_STATIC, StateNode, TFMessage
from ntuhr_description.walking import WalkingController
from tests.helpers import NodeHarness, harness_factory, parameter_overrides

pytestmark = pytest.mark.node


class Harness(NodeHarness):
    def __init__(self, ctx, **params) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import String

        from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED, QOS_SENSOR

        node = StateNode(context=ctx, parameter_overrides=parameter_overrides(params))
        super().__init__(ctx, node, "state_io")
        io = self.io
        self.pub_imu = io.create_publisher(Imu, "/imu", QOS_SENSOR)
        self.pub_js = io.create_publisher(JointState, "/joint_states", QOS_SENSOR)
        self.pub_w = {s: io.create_publisher(WrenchStamped, f"/{s}_sole/wrench", QOS_SENSOR) for s in "lr"}
        self.odom, self.tf, self.tf_static, self.urdf, self.diag = [], [], [], [], []
        io.create_subscription(Odometry, "/odom", self.odom.append, QOS_DEFAULT)
        io.create_subscription(String, "/robot_description", self.urdf.append, QOS_LATCHED)
        io.create_subscription(DiagnosticArray, "/diagnostics", self.diag.append, 50)
        if TFMessage is not None:
            io.create_subscription(TFMessage, "/tf", self.tf.append, QOS_TF)
            io.create_subscription(TFMessage, "/tf_static", self.tf_static.append, QOS_TF_STATIC)


@pytest.fixture
def harness(ros_context):
    yield from harness_factory(Harness, ros_context)


def _send_standing(h: Harness, model, q, k: int, *, fz: float = 8.8) -> None:
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import Imu, JointState

    from ntuhr_bringup.conversions import ns_to_stamp

    stamp = ns_to_stamp(int(1e9) + k * 5_000_000)
    R = model.link_pose(q, "torso")[:3, :3]
    imu = Imu()
    imu.header.stamp, imu.header.frame_id = stamp, "torso"
    a = R.T @ [0.0, 0.0, 9.81]
    imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = (float(v) for v in a)
    h.pub_imu.publish(imu)
    if k % 2 == 0:
        for s in "lr":
            w = WrenchStamped()
            w.header.stamp, w.header.frame_id = stamp, f"{s}_sole"
            w.wrench.force.z = fz
            h.pub_w[s].publish(w)
        js = JointState()
        js.header.stamp = stamp
        js.name, js.position = list(model.joint_names), [float(v) for v in q]
        h.pub_js.publish(js)
    # in step with the node, as the sensors are with a paced simulation: a feed that outran it
    # would fill its queues with samples it then drops, and every stamp check would race
    ns = int(1e9) + k * 5_000_000
    try:
        h.spin_until(lambda: h.node._last_imu_ns >= ns and not h.node._pending, 0.5, "the sample taken")  # noqa: SLF001
    except AssertionError:
        pass  # a sample the node drops on purpose (before a reset, a new time line) is never taken


def test_standing_robot_gets_odometry_and_its_transform_tree(harness):
    h = harness(start_x=0.5, start_y=-0.25, start_yaw=0.5)
    model = load_model("ntuhr2")
    q = WalkingController(model).joint_vector()
    h.spin_until(lambda: h.pub_js.get_subscription_count() > 0 and h.pub_imu.get_subscription_count() > 0,
                 20, "the node's subscriptions")
    k = 0

    def feed() -> bool:
        nonlocal k
        _send_standing(h, model, q, k)
        k += 1
        return len(h.odom) >= 5 and (TFMessage is None or (h.tf and h.tf_static))

    h.spin_until(feed, 30, "/odom and /tf")
    o = h.odom[-1]
    assert (o.header.frame_id, o.child_frame_id) == ("odom", "base_link")
    # the feet's mid-point is at the start pose, facing start_yaw
    base = np.array([o.pose.pose.position.x, o.pose.pose.position.y])
    feet = [model.link_pose(q, model.leg(s).sole_link)[:2, 3] for s in ("left", "right")]
    c, s = math.cos(0.5), math.sin(0.5)
    mid = base + np.array([[c, -s], [s, c]]) @ ((feet[0] + feet[1]) / 2)
    assert mid == pytest.approx([0.5, -0.25], abs=1e-3)
    h.spin_until(lambda: bool(h.urdf), 10, "/robot_description")
    assert "<robot" in h.urdf[0].data and 'name="left_camera_optical_frame"' in h.urdf[0].data
    if TFMessage is None:
        pytest.skip("tf2_msgs is not built here: /odom and /robot_description checked")
    static = {(t.header.frame_id, t.child_frame_id) for t in h.tf_static[-1].transforms}
    assert {("map", "odom"), ("base_link", "pelvis"), ("head", "left_camera_link"),
            ("left_camera_link", "left_camera_optical_frame")} <= static
    moving = {(t.header.frame_id, t.child_frame_id) for m in h.tf for t in m.transforms}
    assert ("odom", "base_link") in moving
    assert len([p for p in moving if p[0] != "odom"]) == model.dof  # every movable joint


def test_malformed_joint_states_are_counted_and_the_node_keeps_serving(harness):
    from sensor_msgs.msg import JointState

    h = harness()
    h.spin_until(lambda: h.pub_js.get_subscription_count() > 0, 20, "subscription")
    bad = JointState()
    bad.name, bad.position = ["l_knee", "r_knee"], [0.1]
    h.pub_js.publish(bad)

    def counted() -> bool:
        for m in h.diag:
            for st in m.status:
                if st.name.startswith("ntuhr_state") and any(kv.key == "rejected" for kv in st.values):
                    return True
        return False

    h.spin_until(counted, 20, "a 'rejected' counter on /diagnostics")
    assert any("2 names but 1 positions" in st.message for m in h.diag for st in m.status)


def test_foxglove_bridge_serves_the_transform_tree_and_the_description(ros_context):
    import threading

    from rclpy.executors import MultiThreadedExecutor
    from rclpy.serialization import deserialize_message

    from ntuhr_bringup.foxglove_bridge import FoxgloveBridge
    from tests.helpers import foxglove_message, free_port, spin_until

    if TFMessage is None:
        pytest.skip("tf2_msgs is not built here")
    port = free_port()
    state = StateNode(context=ros_context)
    bridge = FoxgloveBridge(port=port, context=ros_context)
    ex = MultiThreadedExecutor(context=ros_context)
    ex.add_node(state)
    ex.add_node(bridge)
    wanted = {"/tf": "tf2_msgs/TFMessage", "/tf_static": "tf2_msgs/TFMessage", "/robot_description": "std_msgs/String"}
    spin_until(ex, lambda: set(wanted) <= set(bridge._channels), 30, "the bridge's channels")  # noqa: SLF001
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05) for _ in iter(stop.is_set, True)])
    spinner.start()

    try:
        # a latched message reaches late subscribers once: published again while waiting
        payload = foxglove_message(port, wanted, "/tf_static", state._publish_static)  # noqa: SLF001
    finally:
        stop.set()
        spinner.join(timeout=5)
        bridge.shutdown()
        bridge.destroy_node()
        state.destroy_node()
    msg = deserialize_message(payload, TFMessage)
    assert ("head", "left_camera_link") in {(t.header.frame_id, t.child_frame_id) for t in msg.transforms}


def test_encoder_samples_wait_for_the_force_samples_of_their_stamp(harness):
    """DDS delivers the senses in any order: the leg odometry of an instant runs once the
    IMU and both sole forces of that instant are in."""
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import Imu, JointState

    from ntuhr_bringup.conversions import ns_to_stamp

    h = harness()
    model = load_model("ntuhr2")
    q = WalkingController(model).joint_vector()
    h.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (h.pub_js, h.pub_imu, *h.pub_w.values())),
                 20, "the node's subscriptions")
    R = model.link_pose(q, "torso")[:3, :3]
    a = R.T @ [0.0, 0.0, 9.81]
    stamps = [ns_to_stamp(int(1e9) + k * 10_000_000) for k in range(10)]
    for st in stamps:
        imu = Imu()
        imu.header.stamp = st
        imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z = (float(v) for v in a)
        h.pub_imu.publish(imu)
        js = JointState()
        js.header.stamp = st
        js.name, js.position = list(model.joint_names), [float(v) for v in q]
        h.pub_js.publish(js)
    h.spin_until(lambda: len(h.node._pending) == len(stamps), 10, "the encoder samples queued")  # noqa: SLF001
    assert h.odom == []
    for st in stamps:
        for s in "lr":
            w = WrenchStamped()
            w.header.stamp = st
            w.wrench.force.z = 8.8
            h.pub_w[s].publish(w)
    h.spin_until(lambda: not h.node._pending and h.odom, 10, "the odometry once the forces came")  # noqa: SLF001


def test_a_restarted_simulation_starts_the_estimate_again_from_the_start_pose(harness):
    """Sim time going back (the simulation restarted by bringup, a looped bag) made every
    later IMU sample 'out of order': the estimate stood still for good. Now it is a new time
    line, said on /diagnostics, and the odometry goes on from the start pose."""
    from ntuhr_bringup.conversions import stamp_to_ns

    h = harness(start_x=0.5)
    model = load_model("ntuhr2")
    q = WalkingController(model).joint_vector()
    h.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (h.pub_js, h.pub_imu, *h.pub_w.values())),
                 20, "the node's subscriptions")
    k = 2000  # 11 s of sim time
    last_k = None  # the last sample to send on this time line (None: no end)

    def feed(until) -> bool:
        """Send the next sample (until ``last_k``), then test ``until``: a feed that outran the
        node would fill its queues with samples it then drops, stamped ever later."""
        nonlocal k
        if last_k is None or k <= last_k:
            _send_standing(h, model, q, k)
            k += 1
        return until()

    h.spin_until(lambda: feed(lambda: len(h.odom) >= 3), 30, "/odom on the first time line")
    assert stamp_to_ns(h.odom[-1].header.stamp) > 10_000_000_000
    k, last_k = 0, 800  # the simulation restarted: its first 4 s of sim time
    n = len(h.odom)
    h.spin_until(lambda: feed(lambda: len(h.odom) >= n + 3 and stamp_to_ns(h.odom[-1].header.stamp) < 5_000_000_000),
                 30, "/odom on the new time line")
    assert h.node.diag.counter("time_jumps") == 1
    assert h.odom[-1].pose.pose.position.x == pytest.approx(0.5, abs=0.05)


def _feed_until(h: Harness, model, q, k0: int, until, what: str) -> int:
    k = k0

    def feed() -> bool:
        nonlocal k
        _send_standing(h, model, q, k)
        k += 1
        return until()

    h.spin_until(feed, 30, what)
    return k


def test_the_simulations_reset_starts_the_estimate_again_at_the_pose_it_announces(harness):
    """The simulation's ~/reset puts the robot back on its start pose without sending time
    back: the estimate used to go on from where the robot had been. Now the announced reset
    starts it again there, and samples stamped before the reset are dropped."""
    from geometry_msgs.msg import PoseStamped

    from ntuhr_bringup.conversions import ns_to_stamp, stamp_to_ns
    from ntuhr_bringup.runtime import QOS_LATCHED

    h = harness(start_x=0.5)
    model = load_model("ntuhr2")
    q = WalkingController(model).joint_vector()
    pub = h.io.create_publisher(PoseStamped, "/ntuhr_sim/last_reset", QOS_LATCHED)
    h.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (h.pub_js, h.pub_imu, *h.pub_w.values(), pub)),
                 20, "the node's subscriptions")
    k = _feed_until(h, model, q, 0, lambda: len(h.odom) >= 3, "/odom before the reset")
    assert h.odom[-1].pose.pose.position.x == pytest.approx(0.5, abs=0.05)
    reset_ns = int(1e9) + (k + 10) * 5_000_000
    event = PoseStamped()
    event.header.stamp = ns_to_stamp(reset_ns)
    event.pose.position.x, event.pose.position.y = -0.3, 0.2
    event.pose.orientation.z, event.pose.orientation.w = np.sin(0.25), np.cos(0.25)  # yaw 0.5
    pub.publish(event)
    k = _feed_until(h, model, q, k, lambda: h.node.diag.counter("resets") == 1, "the reset taken")
    n = len(h.odom)
    _feed_until(h, model, q, k, lambda: len(h.odom) >= n + 3, "/odom after the reset")
    assert stamp_to_ns(h.odom[-1].header.stamp) > reset_ns
    o = h.odom[-1].pose.pose
    feet = [model.link_pose(q, model.leg(s).sole_link)[:2, 3] for s in ("left", "right")]
    c, s = math.cos(0.5), math.sin(0.5)
    mid = np.array([o.position.x, o.position.y]) + np.array([[c, -s], [s, c]]) @ ((feet[0] + feet[1]) / 2)
    assert mid == pytest.approx([-0.3, 0.2], abs=1e-3)
    assert 2 * math.atan2(o.orientation.z, o.orientation.w) == pytest.approx(0.5, abs=1e-3)
    # a late sample of the robot before the reset (stamped before it, arriving after it) is
    # dropped and counted, not integrated; sent here, so the check does not depend on how far
    # the feed ran ahead of the node when the reset came
    # (a force sample: a late IMU sample from further back would be a time jump instead)
    from geometry_msgs.msg import WrenchStamped

    late = WrenchStamped()
    late.header.stamp = ns_to_stamp(reset_ns - 5_000_000)
    late.wrench.force.z = 8.8
    before = h.node.diag.counter("pre_reset_samples")
    h.pub_w["l"].publish(late)
    h.spin_until(lambda: h.node.diag.counter("pre_reset_samples") > before, 10, "the late pre-reset sample dropped")
    assert h.odom[-1].pose.pose == o


def test_a_restarted_node_continues_from_the_checkpoint_of_its_run(ros_context, tmp_path):
    """A restarted state node used to start again from the start pose wherever the robot
    stood. A node of the same run (same state directory) now continues from the checkpoint
    the killed one left, when its first IMU sample is of the same time line and recent;
    a checkpoint of another run (sim time earlier than the checkpoint's) is not used."""
    from ntuhr_bringup.conversions import stamp_to_ns
    from ntuhr_description import checkpoint

    model = load_model("ntuhr2")
    q = WalkingController(model).joint_vector()
    def make(**params):
        return Harness(ros_context, **params)

    first = make(start_x=0.5, start_y=-0.2, checkpoint_dir=str(tmp_path), checkpoint_period_s=0.05)
    first.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (first.pub_js, first.pub_imu,
                                                                          *first.pub_w.values())), 20, "subscriptions")
    k = _feed_until(first, model, q, 0, lambda: len(first.odom) >= 10 and (tmp_path / checkpoint.FILE_NAME).exists(),
                    "/odom and a checkpoint")
    before = first.odom[-1].pose.pose.position
    ckpt_ns, _ = checkpoint.read(tmp_path / checkpoint.FILE_NAME)
    first.close()
    # the same run: a node configured with the start pose (0, 0) goes on from (0.5, -0.2)
    second = make(checkpoint_dir=str(tmp_path))
    second.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (second.pub_js, second.pub_imu,
                                                                           *second.pub_w.values())), 20, "subscriptions")
    k = _feed_until(second, model, q, k + 100, lambda: len(second.odom) >= 3, "/odom of the restarted node")
    assert second.node.diag.counter("checkpoint_restored") == 1
    after = second.odom[-1].pose.pose.position
    assert (after.x, after.y, after.z) == pytest.approx((before.x, before.y, before.z), abs=1e-6)
    assert stamp_to_ns(second.odom[-1].header.stamp) > ckpt_ns
    second.close()
    # another run: sim time before the checkpoint's; the start pose
    third = make(checkpoint_dir=str(tmp_path))
    third.spin_until(lambda: all(p.get_subscription_count() > 0 for p in (third.pub_js, third.pub_imu,
                                                                          *third.pub_w.values())), 20, "subscriptions")
    _feed_until(third, model, q, 0, lambda: len(third.odom) >= 3, "/odom of a node of another run")
    assert third.node.diag.counter("checkpoint_restored") == 0
    assert third.odom[-1].pose.pose.position.x == pytest.approx(0.0, abs=0.05)
    third.close()


@pytest.mark.slow
def test_the_estimate_follows_the_simulation_back_to_its_start_pose_on_reset(ros_context):
    """The simulation and the state node in one process: the robot walks 3 steps, the sim's
    ~/reset puts it back, and /odom comes back to the start pose with the ground truth (it
    used to stay where the robot had walked to)."""
    from nav_msgs.msg import Odometry
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from std_srvs.srv import Trigger
    from visualization_msgs.msg import MarkerArray

    from ntuhr_bringup.conversions import footsteps_to_markers, stamp_to_ns
    from ntuhr_bringup.runtime import QOS_DEFAULT
    from ntuhr_common.types import Footstep
    from ntuhr_description.sim_node import SimNode
    from ntuhr_description.walking import scripted_footsteps
    from tests.helpers import spin_until

    # paced, as in the bringup: an unpaced physics thread in this process starves the
    # estimator of the GIL, and a starved estimator drops the samples it needs to switch stance
    sim = SimNode(context=ros_context, parameter_overrides=parameter_overrides(
        {"real_time": True, "camera_rate_hz": 0.0, "render_process": False}))
    state = StateNode(context=ros_context)
    io = Node("reset_probe", context=ros_context)
    ex = MultiThreadedExecutor(num_threads=3, context=ros_context)
    for n in (sim, state, io):
        ex.add_node(n)
    odom, truth = [], []
    io.create_subscription(Odometry, "/odom", odom.append, QOS_DEFAULT)
    io.create_subscription(Odometry, "/ground_truth/odom", truth.append, QOS_DEFAULT)
    steps = io.create_publisher(MarkerArray, "/footsteps", QOS_DEFAULT)
    try:
        spin_until(ex, lambda: len(odom) > 5 and steps.get_subscription_count() > 0, 30.0, "/odom")
        stance = {"left": Footstep("left", 0.0, 0.04, 0.0), "right": Footstep("right", 0.0, -0.04, 0.0)}
        steps.publish(footsteps_to_markers(scripted_footsteps(stance, 3, length_m=0.06)))
        spin_until(ex, lambda: odom[-1].pose.pose.position.x > 0.12, 90.0, "/odom walking forward")
        client = io.create_client(Trigger, "/ntuhr_sim/reset")
        spin_until(ex, client.service_is_ready, 10.0, "the reset service")
        future = client.call_async(Trigger.Request())
        spin_until(ex, future.done, 20.0, "the reset answer")
        assert future.result().success
        spin_until(ex, lambda: state.diag.counter("resets") == 1, 20.0, "the state node taking the reset")
        reset_ns = state._reset_ns  # noqa: SLF001
        spin_until(ex, lambda: len([o for o in odom if stamp_to_ns(o.header.stamp) > reset_ns + int(5e8)]) > 3
                   and stamp_to_ns(truth[-1].header.stamp) > reset_ns + int(5e8), 30.0, "/odom after the reset")
        est, true = odom[-1].pose.pose.position, truth[-1].pose.pose.position
        after = [(stamp_to_ns(o.header.stamp) - reset_ns, round(o.pose.pose.position.x, 3)) for o in odom[-40:]]
        assert abs(est.x) < 0.01 and abs(est.y) < 0.01, (true, after, dict(state.diag._counters))
        assert math.hypot(est.x - true.x, est.y - true.y) < 0.005
        assert state.diag.counter("time_jumps") == 0
    finally:
        ex.shutdown()
        for n in (io, state, sim):
            n.destroy_node()
