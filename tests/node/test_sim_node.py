"""The simulation node in-process: walks /footsteps, publishes its state, survives bad commands."""

from __future__ import annotations

import math

import pytest

pytestmark = pytest.mark.node


def _node_and_probe(ros_context, **params):
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.parameter import Parameter

    from ntuhr_description.sim_node import SimNode

    overrides = [Parameter(k, value=v) for k, v in params.items()]
    node = SimNode(context=ros_context, parameter_overrides=overrides)
    probe = Probe(ros_context)
    executor = MultiThreadedExecutor(num_threads=2, context=ros_context)
    executor.add_node(node)
    executor.add_node(probe.node)
    return node, probe, executor


class Probe:
    """A test node: records what the simulation publishes, sends it commands."""

    def __init__(self, ctx) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Odometry
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import CameraInfo, Image, JointState
        from trajectory_msgs.msg import JointTrajectory
        from visualization_msgs.msg import MarkerArray

        from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_SENSOR

        self.node = Node("sim_probe", context=ctx)
        self.odom: list = []
        self.joints: list = []
        self.clock: list = []
        self.images: list = []
        self.infos: list = []
        self.diag: list[str] = []
        self.diag_keys: set[str] = set()
        n = self.node
        # the simulator's truth (the stack's /odom is the state node's estimate)
        n.create_subscription(Odometry, "/ground_truth/odom", self.odom.append, QOS_DEFAULT)
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import Imu

        self.imu: list = []
        self.wrench: dict[str, list] = {"l": [], "r": []}
        n.create_subscription(Imu, "/imu", self.imu.append, QOS_SENSOR)
        for side in "lr":
            n.create_subscription(WrenchStamped, f"/{side}_sole/wrench", self.wrench[side].append, QOS_SENSOR)
        n.create_subscription(JointState, "/joint_states", self.joints.append, QOS_SENSOR)
        n.create_subscription(Clock, "/clock", self.clock.append, QOS_DEFAULT)
        n.create_subscription(Image, "/stereo/left/image_raw", self.images.append, QOS_SENSOR)
        n.create_subscription(CameraInfo, "/stereo/right/camera_info", self.infos.append, QOS_SENSOR)
        n.create_subscription(DiagnosticArray, "/diagnostics",
                              self._on_diag, QOS_DEFAULT)
        self.pub_steps = n.create_publisher(MarkerArray, "/footsteps", QOS_DEFAULT)
        self.pub_cmd = n.create_publisher(JointTrajectory, "/joint_commands", QOS_DEFAULT)

    def command(self, names, positions, t_s=0.5):
        from builtin_interfaces.msg import Duration
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        msg = JointTrajectory(joint_names=list(names))
        msg.points = [JointTrajectoryPoint(positions=[float(v) for v in positions],
                                           time_from_start=Duration(sec=int(t_s), nanosec=int((t_s % 1) * 1e9)))]
        self.pub_cmd.publish(msg)

    def _on_diag(self, msg) -> None:
        self.diag.extend(s.message for s in msg.status)
        self.diag_keys.update(kv.key for s in msg.status for kv in s.values)

    def saw(self, text: str) -> bool:
        return any(text in m for m in self.diag)

    def saw_value(self, key: str) -> bool:
        return key in self.diag_keys


@pytest.mark.slow
def test_sim_node_walks_footsteps_and_rejects_bad_commands(ros_context, tmp_path):
    import cv2
    import numpy as np

    from ntuhr_bringup.conversions import footsteps_to_markers, image_to_array
    from ntuhr_common.types import Footstep
    from ntuhr_description.walking import scripted_footsteps
    from tests.helpers import spin_until

    face = tmp_path / "face.png"  # a billboard 1 m ahead, facing the robot
    cv2.imwrite(str(face), np.random.default_rng(1).integers(0, 255, (64, 48, 3), dtype=np.uint8))
    node, probe, ex = _node_and_probe(ros_context, real_time=False, camera_rate_hz=2.0,
                                      render_process=False, face_images=[str(face)],
                                      face_poses=[1.0, 0.0, 0.4, math.pi])
    try:
        spin_until(ex, lambda: len(probe.odom) > 2 and len(probe.joints) > 2 and len(probe.clock) > 2,
                   20.0, "state topics")
        assert probe.odom[-1].header.frame_id == "map" and probe.odom[-1].child_frame_id == "base_link"
        spin_until(ex, lambda: probe.imu and probe.wrench["l"] and probe.wrench["r"], 20.0, "the senses")
        imu = probe.imu[-1]
        assert imu.header.frame_id == "torso" and imu.orientation_covariance[0] == -1.0
        a = imu.linear_acceleration
        assert math.sqrt(a.x ** 2 + a.y ** 2 + a.z ** 2) == pytest.approx(9.81, abs=0.3)
        fz = probe.wrench["l"][-1].wrench.force.z + probe.wrench["r"][-1].wrench.force.z
        assert fz == pytest.approx(node.sim.total_mass() * 9.81, rel=0.1)
        assert probe.wrench["l"][-1].header.frame_id == "l_sole"
        assert abs(probe.odom[-1].pose.pose.position.x) < 0.02  # starts at the map origin
        assert len(probe.joints[-1].name) == 24

        # a plan from where the robot stands: the stance pair, then 3 steps of 0.06 m
        stance = {"left": Footstep("left", 0.0, 0.04, 0.0), "right": Footstep("right", 0.0, -0.04, 0.0)}
        probe.pub_steps.publish(footsteps_to_markers(scripted_footsteps(stance, 3, length_m=0.06)))
        spin_until(ex, lambda: probe.saw("walking 4 steps"), 30.0, "the plan accepted")
        spin_until(ex, lambda: probe.odom[-1].pose.pose.position.x > 0.12, 60.0, "/odom moving forward")

        # bad joint commands: each rejected with its reason, the node keeps publishing
        probe.command(["neck_yaw"], [math.nan])
        spin_until(ex, lambda: probe.saw("not finite for ['neck_yaw']"), 10.0, "NaN rejected")
        probe.command(["no_such_joint"], [0.1])
        spin_until(ex, lambda: probe.saw("unknown joint(s) ['no_such_joint']"), 10.0, "unknown joint rejected")
        probe.command(["l_knee"], [0.5])
        spin_until(ex, lambda: probe.saw("are leg joints"), 10.0, "leg joint rejected")
        # beyond the limit: clamped and carried out (ramped)
        probe.command(["neck_yaw"], [5.0])
        spin_until(ex, lambda: probe.saw("clamped into the joint limits: ['neck_yaw']"), 10.0, "clamped")
        idx = probe.joints[-1].name.index("neck_yaw")
        upper = node.sim.model.upper[node.sim.model.index["neck_yaw"]]
        spin_until(ex, lambda: abs(probe.joints[-1].position[idx] - upper) < 0.05, 60.0,
                   "neck_yaw at its upper limit")

        # a plan far from the robot is refused with the reason
        far = [Footstep(s.side, s.x + 1.0, s.y, s.yaw) for s in scripted_footsteps(stance, 2)]
        probe.pub_steps.publish(footsteps_to_markers(far))
        spin_until(ex, lambda: probe.saw("/footsteps rejected: the plan does not start where the robot stands"),
                   30.0, "far plan rejected")

        n_joints = len(probe.joints)
        spin_until(ex, lambda: len(probe.joints) > n_joints + 5, 20.0, "still publishing")
        assert not node._fell

        # ~/reset puts the robot back on its start pose
        from std_srvs.srv import Trigger

        client = probe.node.create_client(Trigger, "/ntuhr_sim/reset")
        spin_until(ex, client.service_is_ready, 10.0, "the reset service")
        future = client.call_async(Trigger.Request())
        spin_until(ex, future.done, 20.0, "the reset answer")
        assert future.result().success
        n_odom = len(probe.odom)
        spin_until(ex, lambda: len(probe.odom) > n_odom + 3, 20.0, "odom after the reset")
        assert abs(probe.odom[-1].pose.pose.position.x) < 0.02

        # the stereo pair and its calibration
        spin_until(ex, lambda: probe.images and probe.infos, 30.0, "stereo images")
        img = image_to_array(probe.images[-1])
        assert img.shape == (240, 320, 3) and img.std() > 5.0
        info = probe.infos[-1]
        assert info.header.frame_id == "right_camera_optical_frame"
        assert info.p[3] == pytest.approx(-info.k[0] * 0.06, rel=1e-3)
    finally:
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()
        probe.node.destroy_node()


@pytest.mark.slow
def test_sim_node_builds_its_world_from_a_map_file_and_reports_obstacle_contacts(ros_context, tmp_path):
    from tests.helpers import spin_until

    # a Moving AI map (0.05 m cells): one wall segment right beside the robot's left arm
    rows = ["".join("@" if (r == 11 and 8 <= c <= 11) else "." for c in range(20)) for r in range(20)]
    path = tmp_path / "touch.map"
    path.write_text("type octile\nheight 20\nwidth 20\nmap\n" + "\n".join(rows[::-1]) + "\n")
    node, probe, ex = _node_and_probe(ros_context, real_time=False, camera_rate_hz=0.0,
                                      map_file=str(path), start_x=0.5, start_y=0.5)
    try:
        assert len(node.sim.world.boxes) == 1
        box = node.sim.world.boxes[0]
        assert box.center[1] == pytest.approx(0.575) and box.size[:2] == pytest.approx((0.2, 0.05))
        spin_until(ex, lambda: probe.saw("the robot touches an obstacle"), 20.0, "obstacle contact reported")
        spin_until(ex, lambda: len(probe.odom) > 2, 10.0, "odometry")
        # odom = map at the start pose: the first sample (the unpaced robot then stands against
        # the wall for as much sim time as the machine is fast, and the contact nudges it)
        p = probe.odom[0].pose.pose.position
        assert abs(p.x - 0.5) < 0.05 and abs(p.y - 0.5) < 0.05
    finally:
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()
        probe.node.destroy_node()


@pytest.mark.slow
def test_every_due_camera_pair_is_published_even_when_the_physics_outruns_the_renderer(ros_context):
    # Unpaced, the physics alone runs several times faster than two render processes: the
    # simulated time must still not run past a due pair. Every pair of the camera period
    # comes, stamped on it, none skipped, and the physics' wait is on /diagnostics.
    import numpy as np

    from tests.helpers import spin_until

    node, probe, ex = _node_and_probe(ros_context, real_time=False, camera_rate_hz=10.0, render_process=True)
    try:
        spin_until(ex, lambda: len(probe.images) >= 12, 120.0, "twelve left images")
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in probe.images]
        gaps = np.diff(stamps)
        assert gaps.max() == pytest.approx(0.1, abs=1e-6) and gaps.min() == pytest.approx(0.1, abs=1e-6)
        assert node.diag.counter("camera_frames_skipped") == 0
        assert node.diag.counter("camera_frames_missed") == 0
        spin_until(ex, lambda: probe.saw_value("camera_wait_s"), 30.0, "camera_wait_s on /diagnostics")
    finally:
        ex.shutdown(timeout_sec=2.0)
        node.destroy_node()
        probe.node.destroy_node()


def test_a_callback_gets_the_simulation_lock_while_the_unpaced_physics_runs(ros_context):
    """The unpaced physics loop takes its lock back right after each tick; a callback that
    waits for it (a /joint_commands, a reset, a map) says so, and the loop pauses for it.
    Two busy processes stand for a loaded machine: every one of 100 takes is served within
    a tenth of a second."""
    import subprocess
    import sys
    import time

    from ntuhr_description.sim_node import SimNode
    from tests.helpers import parameter_overrides

    node = SimNode(context=ros_context, parameter_overrides=parameter_overrides(
        {"real_time": False, "camera_rate_hz": 0.0, "render_process": False}))
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        t_end = time.monotonic() + 30.0
        while node.sim.time_s < 0.5 and time.monotonic() < t_end:  # the loop is running
            time.sleep(0.01)
        waits = []
        for _ in range(100):
            t0 = time.perf_counter()
            with node._lock_for_callback():  # noqa: SLF001
                waits.append(time.perf_counter() - t0)
            time.sleep(0.005)
        assert max(waits) < 0.1, sorted(waits)[-5:]
        assert node._lock_waiters == 0  # noqa: SLF001
    finally:
        for h in hogs:
            h.kill()
            h.wait()
        node.destroy_node()


def test_joint_ramps_follow_the_points_within_the_velocity_limit():
    import numpy as np

    from ntuhr_description.sim_node import JointRamps

    ramps = JointRamps(max_velocity=1.0)
    q = np.zeros(3)
    # joint 1 to 0.5 rad in 1 s, then to -0.5 rad 0.5 s later (too fast: stretched to 1 s)
    slowed = ramps.command([1], q, [(1.0, np.array([0.5])), (1.5, np.array([-0.5]))], now_s=10.0)
    assert slowed
    values = []
    for t in np.arange(10.0, 12.5, 0.005):
        ramps.apply(q, t)
        values.append(q[1])
    values = np.array(values)
    assert values[0] == 0.0 and values[-1] == pytest.approx(-0.5)
    assert np.max(np.abs(np.diff(values))) <= 1.0 * 0.005 + 1e-9  # never faster than 1 rad/s
    assert values[200] == pytest.approx(0.5, abs=1e-6)  # on the first point at t = 11 s
    assert q[0] == 0.0 and q[2] == 0.0  # the other joints untouched
    assert not ramps.moving
