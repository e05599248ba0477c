"""The simulation node: the simulated NTUHR-II the whole stack runs against.

PyBullet in DIRECT mode with a fixed 1 kHz step (:class:`~ntuhr_description.sim.Simulation`),
stepped by a dedicated thread at the 200 Hz control rate of the walking controller, paced to
the wall clock (``real_time``) or as fast as it goes. It publishes simulated time on
``/clock`` so the other nodes run with ``use_sim_time``.

Topics
------
published: ``/clock`` (rosgraph_msgs/Clock), the robot's senses
(:mod:`ntuhr_description.sensors`, seeded noise and bias): ``/imu`` (sensor_msgs/Imu, frame
``torso``, every control tick = 200 Hz of sim time; angular velocity and specific force, no
orientation: ``orientation_covariance[0] = -1``), ``/joint_states`` (sensor_msgs/JointState,
the encoders), ``/l_sole/wrench`` and ``/r_sole/wrench`` (geometry_msgs/WrenchStamped, in
``l_sole`` / ``r_sole``, with the joint states); ``/ground_truth/odom`` (nav_msgs/Odometry,
the simulator's true pose of ``base_link`` in ``odom`` = map: for scoring only, no node of the
stack subscribes to it), ``/stereo/{left,right}/image_raw``
(rgb8) and ``/stereo/{left,right}/camera_info`` (rendered by TinyRenderer in a second process
that mirrors the robot, so rendering does not stall the physics), ``/diagnostics``.

service: ``~/reset`` (std_srvs/Trigger): the robot back on its start pose, standing.

subscribed: ``/footsteps`` (visualization_msgs/MarkerArray, the footstep contract, in map;
the plan starts with the stance pair; it is re-anchored onto the robot or rejected with the
reason; a new plan replaces the rest of the running one at its next double support),
``/joint_commands`` (trajectory_msgs/JointTrajectory for the arms, waist and neck: unknown
joints, leg joints and non-finite values reject the message with a status; values beyond the
limits are clamped; every motion is ramped, at most ``joint_command_max_velocity``).

The walking controller's closed-loop foot placement takes the sole poses from ``feedback``:
``estimated`` (default: a :class:`~ntuhr_description.estimation.StateEstimator` run in this
process on the very samples it publishes, at the control tick, as the robot's own control
loop would), ``ground_truth`` (the simulator's: a reference only) or ``open_loop``.

The node never dies of a bad message: each one is answered by a log line and a
``/diagnostics`` status.
"""

from __future__ import annotations

import contextlib
import math
import queue
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
from nav_msgs.msg import OccupancyGrid, Odometry  # noqa: E402
from rcl_interfaces.msg import ParameterType, SetParametersResult  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, Imu, JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from ntuhr_bringup.conversions import (
    MessageError,
    array_to_image,
    camera_info_to_msg,
    markers_to_footsteps,
    occupancy_grid_to_map,
    odometry_to_msg,
    pose2d_to_pose_stamped,
    seconds_to_stamp,
)
from ntuhr_bringup.rate import RateCheck
from ntuhr_bringup.runtime import (
    QOS_DEFAULT,
    QOS_LATCHED,
    QOS_SENSOR,
    QOS_STREAM,
    Diagnostics,
    declare_parameters,
    float_range,
    int_range,
    run_node,
)
from ntuhr_bringup.validate import InputGuard, check_count, check_grid
from ntuhr_common.geometry import matrix_to_quaternion
from ntuhr_common.types import Footstep, Pose2D
from ntuhr_description import raw_senses
from ntuhr_description.errors import DescriptionError  # noqa: E402
from ntuhr_description.gait import GaitConfig  # noqa: E402
from ntuhr_description.render import StereoWorker  # noqa: E402
from ntuhr_description.walker import CONTROL_DT_S, SimWalker, WorldSpec, build_simulation  # noqa: E402
from ntuhr_description.walking import WalkingConfig, WalkingController  # noqa: E402

RENDER_TIMEOUT_S = 2.0  # wall time a due camera pair waits for a busy renderer / publisher
LOCK_HANDOVER_S = 0.0005  # the physics loop's pause after a tick while a callback waits for its lock

# name -> (default, description, ParameterDescriptor extras)
PARAMETERS: dict[str, tuple[Any, str, dict]] = {
    "map_file": ("", "map file for the world (ROS .yaml or Moving AI .map); obstacles become textured boxes",
                {"read_only": True}),
    "map_topic": ("", "OccupancyGrid topic to build the world from (first message; '' = off)",
                 {"read_only": True}),
    "world_seed": (0, "seed of the world's procedural textures",
                  {"read_only": True}),
    "face_images": ([""], "image files of face billboards ('' = none)",
                   {"read_only": True, "type": ParameterType.PARAMETER_STRING_ARRAY}),
    "face_poses": ([0.0], "billboard poses, 4 numbers per image: x, y, z [m] of the centre, yaw [rad] it faces",
                  {"read_only": True, "type": ParameterType.PARAMETER_DOUBLE_ARRAY}),
    "face_width_m": (0.2, "billboard width [m]",
                    {"read_only": True, "floating_point_range": float_range(0.02, 2.0)}),
    "start_x": (0.0, "start position x in map [m]",
               {"read_only": True, "floating_point_range": float_range(-1000.0, 1000.0)}),
    "start_y": (0.0, "start position y in map [m]",
               {"read_only": True, "floating_point_range": float_range(-1000.0, 1000.0)}),
    "start_yaw": (0.0, "start heading in map [rad]",
                 {"read_only": True, "floating_point_range": float_range(-math.pi, math.pi)}),
    "real_time": (True, "pace the physics to the wall clock (false: as fast as possible)",
                 {}),
    "camera_rate_hz": (10.0, "head stereo pair rate [Hz] (0 = no cameras)",
                      {"read_only": True, "floating_point_range": float_range(0.0, 60.0)}),
    "render_process": (True, "render the stereo pair in other processes mirroring the robot (keeps the physics real time)",
                      {"read_only": True}),
    "render_processes": (2, "processes rendering the pair: 2 = one per camera, in parallel; 1 = both in one",
                        {"read_only": True, "type": ParameterType.PARAMETER_INTEGER}),
    "renderer": ("composite", "the render processes' renderer: composite (the floor in compiled code) or "
                 "tiny (TinyRenderer for all; the same images, ~3x the CPU)", {"read_only": True}),
    "clock_rate_hz": (20.0, "/clock rate [Hz of sim time]: every node with use_sim_time takes each one "
                      "(a callback); the stack's sim-time timers are 1 s or longer, now() is read for output stamps",
                     {"read_only": True, "floating_point_range": float_range(1.0, 200.0)}),
    "joint_state_rate_hz": (50.0, "/joint_states rate [Hz of sim time]",
                           {"read_only": True, "floating_point_range": float_range(1.0, 200.0)}),
    "ground_truth_rate_hz": (50.0, "/ground_truth/odom rate [Hz of sim time] (scoring only)",
                            {"read_only": True, "floating_point_range": float_range(1.0, 200.0)}),
    "imu_rate_hz": (200.0, "/imu rate [Hz of sim time] (at most the 200 Hz control tick)",
                   {"read_only": True, "floating_point_range": float_range(1.0, 200.0)}),
    "gyro_noise_rad_s": (0.002, "IMU gyro white noise std per sample [rad/s]",
                        {"read_only": True, "floating_point_range": float_range(0.0, 1.0)}),
    "gyro_bias_rad_s": (0.003, "std of the IMU gyro's constant per-axis bias [rad/s]",
                       {"read_only": True, "floating_point_range": float_range(0.0, 1.0)}),
    "accel_noise_m_s2": (0.03, "IMU accelerometer white noise std per sample [m/s^2]",
                        {"read_only": True, "floating_point_range": float_range(0.0, 10.0)}),
    "accel_bias_m_s2": (0.05, "std of the accelerometer's constant per-axis bias [m/s^2]",
                       {"read_only": True, "floating_point_range": float_range(0.0, 10.0)}),
    "encoder_counts_per_rev": (4096, "joint encoder resolution [counts/rev] (0: exact)",
                              {"read_only": True, "type": ParameterType.PARAMETER_INTEGER}),
    "encoder_noise_rad": (0.0, "joint encoder white noise std [rad]",
                         {"read_only": True, "floating_point_range": float_range(0.0, 0.1)}),
    "force_noise_n": (0.1, "sole force sensor white noise std per component [N]",
                     {"read_only": True, "floating_point_range": float_range(0.0, 10.0)}),
    "sensor_seed": (0, "seed of the sensors' biases and noise",
                   {"read_only": True}),
    "step_period_s": (0.4, "walking step period [s]",
                     {"read_only": True, "floating_point_range": float_range(0.25, 2.0)}),
    "swing_height_m": (0.02, "swing foot lift [m]",
                      {"read_only": True, "floating_point_range": float_range(0.0, 0.06)}),
    "feedback": ("estimated", "what the foot placement closes on: estimated (the state estimator on the robot's sensors), ground_truth (the simulator's sole poses, a reference) or open_loop",
                {"read_only": True}),
    "joint_command_max_velocity": (1.0, "fastest commanded joint motion [rad/s] (changes are ramped)",
                                  {"floating_point_range": float_range(0.05, 6.0)}),
    "solver_iterations": (30, "physics constraint solver iterations per 1 ms step (30 walks as well as 50 and costs a third less)",
                         {"read_only": True}),
    "torso_mass_scale": (1.0, "scale of the torso mass in the physics (model-error tests)",
                        {"read_only": True, "floating_point_range": float_range(0.5, 2.0)}),
    "max_footsteps": (1000, "longest /footsteps plan accepted [steps]; a longer one is refused (its gait is computed under the simulation's lock)",
                     {"integer_range": int_range(1, 100_000), "type": ParameterType.PARAMETER_INTEGER}),
    "max_joint_command_points": (1000, "most points of a /joint_commands trajectory accepted; a longer one is refused",
                                {"integer_range": int_range(1, 100_000), "type": ParameterType.PARAMETER_INTEGER}),
    "max_map_cells": (4_000_000, "largest map_topic grid accepted, width x height [cells]",
                     {"read_only": True, "integer_range": int_range(1, 100_000_000), "type": ParameterType.PARAMETER_INTEGER}),
}


class JointRamps:
    """Piecewise-linear motions of the commanded (non-leg) joints, in simulated time.

    Each commanded joint follows its trajectory's points from where its target is when the
    command arrives; a segment faster than ``max_velocity`` [rad/s] is stretched.
    """

    def __init__(self, max_velocity: float) -> None:
        self.max_velocity = max_velocity
        self._tracks: dict[int, list[tuple[float, float]]] = {}  # joint index -> [(t, value)]

    def command(self, indices: Sequence[int], current: np.ndarray, points: Sequence[tuple[float, np.ndarray]],
                now_s: float) -> bool:
        """Start a motion; returns True if a segment had to be slowed down."""
        slowed = False
        for col, j in enumerate(indices):
            t, v = now_s, float(current[j])
            track = [(t, v)]
            for t_rel, values in points:
                target = float(values[col])
                t_next = max(now_s + t_rel, t + abs(target - v) / self.max_velocity)
                if t_next > now_s + t_rel + 1e-9:
                    slowed = True
                if t_next <= t:
                    t_next = t + 1e-6
                track.append((t_next, target))
                t, v = t_next, target
            self._tracks[j] = track
        return slowed

    def apply(self, q: np.ndarray, now_s: float) -> bool:
        """Write the ramps' values at ``now_s`` into ``q``; True if a motion finished."""
        finished = False
        for j in list(self._tracks):
            track = self._tracks[j]
            ts = [p[0] for p in track]
            vs = [p[1] for p in track]
            q[j] = float(np.interp(now_s, ts, vs))
            if now_s >= ts[-1]:
                del self._tracks[j]
                finished = True
        return finished

    @property
    def moving(self) -> bool:
        return bool(self._tracks)


class SimNode(Node):
    """``ntuhr_sim``: the PyBullet simulation behind ROS topics (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("ntuhr_sim", **kwargs)
        p = declare_parameters(self, PARAMETERS)
        self.diag = Diagnostics(self, "ntuhr_sim: simulation")
        self.guard = InputGuard(self, self.diag, level="error")
        self._lock = threading.Lock()
        self._lock_waiters = 0  # callbacks waiting for self._lock (see _lock_for_callback)
        self._waiters_lock = threading.Lock()
        self._stop = threading.Event()

        # the world: the same in the physics and the rendering process
        billboards = self._billboards(p)
        map_data = None
        self._spec = WorldSpec(seed=p["world_seed"], map_path=p["map_file"] or None, map_data=map_data,
                               billboards=billboards,
                               sim_kwargs={"solver_iterations": int(p["solver_iterations"])})
        self.sim = build_simulation(self._spec)
        if p["torso_mass_scale"] != 1.0:
            self.sim.scale_link_mass("torso", p["torso_mass_scale"])
        model = self.sim.model
        self._make_controller(p)
        self._legs = set(self.ctrl.leg_joints)
        self._leg_idx = [model.index[j] for j in self.ctrl.leg_joints]
        self._upper = self.ctrl.joint_vector()  # targets of all joints; legs overwritten each tick
        self._ramps = JointRamps(p["joint_command_max_velocity"])
        self._fell = False
        self._touching: list[str] = []
        self._contact_text = ""  # the contact warning, kept on /diagnostics while the contact lasts
        self._walk_status = "standing"
        self._plan_lock = threading.Lock()

        self._stereo: StereoWorker | None = None
        self._camera_info: tuple[CameraInfo, CameraInfo] | None = None
        if p["camera_rate_hz"] > 0:
            self._start_cameras(p)

        # ROS interfaces
        self.pub_clock = self.create_publisher(Clock, "/clock", QOS_DEFAULT)
        # the senses: deep queues, the state estimator must lose none of them
        self.pub_joints = self.create_publisher(JointState, "/joint_states", QOS_STREAM)
        self.pub_imu = self.create_publisher(Imu, "/imu", QOS_STREAM)
        self.pub_wrench = {s: self.create_publisher(WrenchStamped, f"/{s[0]}_sole/wrench", QOS_STREAM)
                           for s in ("left", "right")}
        self.pub_truth = self.create_publisher(Odometry, "/ground_truth/odom", QOS_DEFAULT)
        self.pub_img = {s: self.create_publisher(Image, f"/stereo/{s}/image_raw", QOS_SENSOR)
                        for s in ("left", "right")}
        self.pub_info = {s: self.create_publisher(CameraInfo, f"/stereo/{s}/camera_info", QOS_SENSOR)
                         for s in ("left", "right")}
        g = self.guard.guarded
        self.create_subscription(MarkerArray, "/footsteps", g("/footsteps", self._on_footsteps, counter="rejected"),
                                 QOS_DEFAULT)
        self.create_subscription(JointTrajectory, "/joint_commands",
                                 g("/joint_commands", self._on_joint_commands, counter="rejected"), QOS_DEFAULT)
        self.create_service(Trigger, "~/reset", self._on_reset)
        # when and where ~/reset last put the robot (latched): the state node starts its
        # estimate again there, from the samples after that stamp
        self.pub_reset = self.create_publisher(PoseStamped, "~/last_reset", QOS_LATCHED)
        if p["map_topic"]:
            self.create_subscription(OccupancyGrid, p["map_topic"],
                                     g(p["map_topic"], self._on_map, counter="rejected"), QOS_LATCHED)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self._rates = {"clock": p["clock_rate_hz"], "joints": p["joint_state_rate_hz"],
                       "truth": p["ground_truth_rate_hz"], "imu": p["imu_rate_hz"],
                       "camera": p["camera_rate_hz"]}
        self._real_time = p["real_time"]
        self._rtf = 0.0
        self._camera_wait_s = 0.0  # wall time the physics waited for the renderer or the publisher
        # camera pairs published per simulated second against camera_rate_hz
        self._camera_rate = RateCheck("camera_pairs", target_hz=p["camera_rate_hz"]) if p["camera_rate_hz"] > 0 else None
        # messages are built and published by their own thread, off the physics loop's hot path
        self._outbox: queue.SimpleQueue = queue.SimpleQueue()
        self._layouts: dict[tuple, Any] = {}  # the senses' byte layouts (publisher thread only)
        self._pairs_queued = threading.Semaphore(2)  # image pairs waiting in the outbox, at most 2
        self._publisher = threading.Thread(target=self._publish_loop, name="ntuhr-sim-publish", daemon=True)
        self._publisher.start()
        self.diag.ok("standing", rtf=0.0, sim_time_s=0.0)
        self._thread = threading.Thread(target=self._run, name="ntuhr-sim-physics", daemon=True)
        self._thread.start()

    def _make_controller(self, p: dict) -> None:
        """A walking controller standing at the start pose, and the robot placed there."""
        config = WalkingConfig(gait=GaitConfig(step_period_s=p["step_period_s"],
                                               swing_height_m=p["swing_height_m"]))
        w = config.stance_width_m / 2
        x, y, yaw = p["start_x"], p["start_y"], p["start_yaw"]
        c, s = math.cos(yaw), math.sin(yaw)
        feet = {"left": Footstep("left", x - w * s, y + w * c, yaw),
                "right": Footstep("right", x + w * s, y - w * c, yaw)}
        self.ctrl = WalkingController(self.sim.model, feet, config)
        from ntuhr_description.sensors import SensorConfig

        sensors = SensorConfig(
            gyro_noise_rad_s=p["gyro_noise_rad_s"], gyro_bias_rad_s=p["gyro_bias_rad_s"],
            accel_noise_m_s2=p["accel_noise_m_s2"], accel_bias_m_s2=p["accel_bias_m_s2"],
            encoder_counts_per_rev=int(p["encoder_counts_per_rev"]),
            encoder_noise_rad=p["encoder_noise_rad"], force_noise_n=p["force_noise_n"],
            seed=int(p["sensor_seed"]))
        self.walker = SimWalker(self.sim, self.ctrl, feedback=p["feedback"], sensors=sensors)
        self.sim.step(100)  # contacts settle

    @contextlib.contextmanager
    def _lock_for_callback(self) -> Iterator[None]:
        """``self._lock`` for a callback outside the physics thread. The unpaced physics loop
        takes the lock back at once after each tick (a lock is not handed over to its waiter),
        so on a busy machine a callback can wait long for it (the likely cause of a
        /joint_commands not served within 10 s in one CI run, not reproduced); a waiter says
        it waits, and the loop pauses for it after its tick."""
        with self._waiters_lock:
            self._lock_waiters += 1
        try:
            with self._lock:
                yield
        finally:
            with self._waiters_lock:
                self._lock_waiters -= 1

    def _on_reset(self, request, response):
        """``~/reset`` (std_srvs/Trigger): the robot back on its start pose, standing, any
        plan and commanded motion dropped (after a fall, or to start an experiment again)."""
        with self._plan_lock, self._lock_for_callback():
            self._make_controller(self._params())
            self._upper = self.ctrl.joint_vector()
            self._ramps = JointRamps(self._ramps.max_velocity)
            self._fell = False
            self._walk_status = "standing"
            t = self.sim.time_s
            p = self._params()
            start = Pose2D(float(p["start_x"]), float(p["start_y"]), float(p["start_yaw"]))
            self.pub_reset.publish(pose2d_to_pose_stamped(start, "map", seconds_to_stamp(t)))
        self.get_logger().info(f"reset to the start pose at t = {t:.2f} s")
        self.diag.ok(f"reset to the start pose at t = {t:.2f} s")
        response.success = True
        response.message = f"reset at t = {t:.2f} s"
        return response

    # ---- parameters -----------------------------------------------------------------------
    def _params(self) -> dict:
        return {n: self.get_parameter(n).value for n in PARAMETERS}

    def _on_set_parameters(self, params) -> SetParametersResult:
        for prm in params:
            if prm.name == "real_time":
                self._real_time = bool(prm.value)
            elif prm.name == "joint_command_max_velocity":
                self._ramps.max_velocity = float(prm.value)
        return SetParametersResult(successful=True)

    def _billboards(self, p: dict) -> tuple:
        """The face billboards: the world file's ``faces:`` list, then ``face_images``.

        A ``data://`` image whose shared data are absent is left out, with one warning; any
        other image that cannot be read stops the node (a wrong path in the user's world).
        """
        from ntuhr_bringup.datapath import data_dir
        from ntuhr_description.world import FaceBillboard, load_billboard_images, read_world_faces

        images = [s for s in p["face_images"] if s]
        poses = list(p["face_poses"])
        if images and len(poses) != 4 * len(images):
            raise ValueError(f"face_poses holds {len(poses)} numbers; {len(images)} images need {4 * len(images)} (x, y, z, yaw each)")
        wanted = list(read_world_faces(p["map_file"])) if p["map_file"] else []
        wanted += [FaceBillboard(path, *(float(v) for v in poses[4 * i:4 * i + 4]), float(p["face_width_m"]))
                   for i, path in enumerate(images)]
        placed, absent = load_billboard_images(wanted)
        if absent:
            what = "no faces placed" if not placed else f"{len(absent)} of {len(wanted)} face billboards left out"
            where = (f"the shared data are not at {data_dir()}; set NTUHR_DATA" if not data_dir().is_dir()
                     else f"e.g. {absent[0].image} is not under {data_dir()}")
            self.get_logger().warn(f"{what}: {len(absent)} data:// image{'s' if len(absent) > 1 else ''} missing ({where})")
        elif placed:
            self.get_logger().info(f"{len(placed)} face billboards placed")
        return tuple((rgb, f.x, f.y, f.z, f.yaw, f.width_m) for rgb, f in placed)

    def _start_cameras(self, p: dict) -> None:
        info = self.sim.camera_info()
        self._camera_info = tuple(self._camera_info_msg(info, side) for side in ("left", "right"))  # type: ignore[assignment]
        if p["render_process"]:
            if p["render_processes"] not in (1, 2):
                raise ValueError(f"render_processes {p['render_processes']} must be 1 or 2")
            try:
                self._stereo = StereoWorker(self._spec, processes=int(p["render_processes"]),
                                            renderer=str(p["renderer"]))
            except RuntimeError as exc:
                self.get_logger().warn(f"{exc}; rendering in the physics thread")
                self._stereo = None

    @staticmethod
    def _camera_info_msg(info, side: str) -> CameraInfo:
        left = side == "left"
        return camera_info_to_msg(info.width, info.height, info.K, info.P_left if left else info.P_right,
                                  frame_id=info.left_frame if left else info.right_frame)

    # ---- callbacks (executor threads) ------------------------------------------------------
    def _on_footsteps(self, msg: MarkerArray) -> None:
        try:
            # one DELETEALL marker, then the steps
            check_count(len(msg.markers), int(self.get_parameter("max_footsteps").value) + 1, "footstep markers")
            steps = markers_to_footsteps(msg)
        except (MessageError, ValueError) as exc:
            self._reject(f"/footsteps rejected: {exc}")
            return
        if not steps:
            # an empty plan (only DELETEALL): stop at the next safe point
            try:
                with self._plan_lock:
                    self.ctrl.stop()
            except DescriptionError as exc:
                self._reject(f"could not stop: {exc}")
                return
            self.diag.ok("stopping at the next double support (empty /footsteps)")
            return
        if self._fell:
            self._reject("/footsteps rejected: the robot has fallen")
            return
        try:
            with self._plan_lock:
                plan = self.ctrl.walk(steps)
        except DescriptionError as exc:
            self._reject(f"/footsteps rejected: {exc}")
            return
        where = ("re-anchored by ({:.3f}, {:.3f}) m".format(*plan.anchor_offset[:2])
                 if plan.anchor_offset is not None else "walked in map as given")
        self._walk_status = f"walking {len(plan.steps)} steps from t = {plan.start_tick * CONTROL_DT_S:.2f} s"
        self.get_logger().info(f"{self._walk_status} ({where})")
        self.diag.ok(self._walk_status)

    def _on_joint_commands(self, msg: JointTrajectory) -> None:
        model = self.sim.model
        try:
            check_count(len(msg.points), int(self.get_parameter("max_joint_command_points").value), "trajectory points")
            check_count(len(msg.joint_names), len(model.index), "joint names")
        except MessageError as exc:
            self._reject(f"/joint_commands rejected: {exc}")
            return
        names = list(msg.joint_names)
        unknown = [n for n in names if n not in model.index]
        if unknown:
            self._reject(f"/joint_commands rejected: unknown joint(s) {unknown}")
            return
        legs = [n for n in names if n in self._legs]
        if legs:
            self._reject(f"/joint_commands rejected: {legs} are leg joints, driven by the walking controller (send /footsteps)")
            return
        if len(set(names)) != len(names) or not msg.points:
            self._reject("/joint_commands rejected: repeated joint names or no points")
            return
        idx = [model.index[n] for n in names]
        points = []
        clamped: set[str] = set()
        t_prev = -1.0
        for k, pt in enumerate(msg.points):
            vals = np.asarray(pt.positions, dtype=float)
            if vals.shape != (len(names),):
                self._reject(f"/joint_commands rejected: point {k} has {vals.size} positions for {len(names)} joints")
                return
            if not np.all(np.isfinite(vals)):
                bad = [names[i] for i in np.flatnonzero(~np.isfinite(vals))]
                self._reject(f"/joint_commands rejected: point {k} is not finite for {bad}")
                return
            t = pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9
            if t < t_prev:
                self._reject(f"/joint_commands rejected: point {k} goes back in time ({t:.3f} s < {t_prev:.3f} s)")
                return
            t_prev = t
            lo, hi = model.lower[idx], model.upper[idx]
            clipped = np.clip(vals, lo, hi)
            clamped |= {names[i] for i in np.flatnonzero(clipped != vals)}
            points.append((t, clipped))
        with self._lock_for_callback():
            slowed = self._ramps.command(idx, self._upper, points, self.sim.time_s)
        if clamped:
            self.diag.count("clamped_commands")
            self.diag.warn(f"/joint_commands clamped into the joint limits: {sorted(clamped)}")
            self.get_logger().warn(f"/joint_commands clamped into the joint limits: {sorted(clamped)}")
        elif slowed:
            self.diag.ok(f"/joint_commands accepted, slowed to {self._ramps.max_velocity:.2f} rad/s")
        else:
            self.diag.ok(f"/joint_commands accepted for {names}")

    def _on_map(self, msg: OccupancyGrid) -> None:
        if getattr(self, "_map_built", False):
            return
        try:
            # a box per obstacle cell in the physics: 1 mm cells is already far finer than any world needs
            check_grid(msg, max_cells=int(self.get_parameter("max_map_cells").value), min_resolution_m=1e-3)
            omap = occupancy_grid_to_map(msg)
            with self._lock_for_callback():
                self.sim.build_world(omap)
            self._map_built = True
        except (MessageError, ValueError, DescriptionError) as exc:
            self._reject(f"map rejected: {exc}")
            return
        if self._stereo is not None:  # the renderer needs the same world
            spec = WorldSpec(seed=self._spec.seed, map_path=self._spec.map_path,
                             map_data=(omap.data, omap.resolution, omap.origin_x, omap.origin_y),
                             billboards=self._spec.billboards)
            old = self._stereo
            try:
                new = StereoWorker(spec, processes=int(self.get_parameter("render_processes").value),
                                   renderer=self._stereo.renderer)
            except RuntimeError as exc:
                self._reject(f"could not restart the renderer with the map: {exc}")
                return
            with self._lock_for_callback():
                self._stereo = new
            old.close()
        self.diag.ok(f"world built from {msg.info.width}x{msg.info.height} map")

    def _reject(self, text: str) -> None:
        self.get_logger().warn(text, throttle_duration_sec=2.0)
        self.diag.count("rejected")
        self.diag.count("rejected_messages")
        self.diag.error(text, last_rejected=text)

    # ---- the physics thread ------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._loop()
        except Exception as exc:  # noqa: BLE001 - report, keep the node (and its topics) alive
            if self._stop.is_set() or not self.context.ok():
                return  # shutting down: the publishers went away under the loop
            self.get_logger().error(f"simulation thread stopped: {type(exc).__name__}: {exc}")
            self.diag.error(f"simulation stopped: {type(exc).__name__}: {exc}")

    def _loop(self) -> None:
        sim = self.sim
        dt = CONTROL_DT_S
        every = {k: max(1, int(round(1.0 / (v * dt)))) if v > 0 else 0 for k, v in self._rates.items()}
        wall0, sim0 = time.perf_counter(), sim.time_s
        rtf_wall, rtf_sim = wall0, sim0
        n = 0
        camera_due = sim.time_s + dt  # the first tick: then every camera period after it
        while not self._stop.is_set():
            with self._lock:
                ctrl = self.ctrl  # replaced by ~/reset
                walker = self.walker  # replaced by ~/reset
                if walker.reading is None:
                    walker.sense()
                legs = ctrl.step(walker.measured_soles())
                if self._ramps.apply(self._upper, sim.time_s) and not self._ramps.moving:
                    ctrl.set_upper_body({n_: float(self._upper[i]) for i, n_ in enumerate(sim.model.joint_names)
                                         if n_ not in self._legs})
                q = self._upper.copy()
                q[self._leg_idx] = legs
                sim.set_joint_targets(q)
                sim.step(walker.substeps)
                reading = walker.sense()
            if self._lock_waiters:  # a callback waits for the lock: let it have it
                time.sleep(LOCK_HANDOVER_S)
            n += 1
            t = sim.time_s
            # one hand-over per tick: each put wakes the publisher thread, which then takes
            # the GIL from this loop
            batch = []
            if every["imu"] and n % every["imu"] == 0:
                batch.append(("imu", reading))
            if every["clock"] and n % every["clock"] == 0:
                batch.append(("clock", t))
            if every["joints"] and n % every["joints"] == 0:
                batch.append(("joints", reading))
            if every["truth"] and n % every["truth"] == 0:
                with self._lock:
                    T = self.sim.base_pose()
                    lin, ang = self.sim.pb.getBaseVelocity(self.sim.robot, physicsClientId=self.sim.client)
                batch.append(("truth", t, T, lin, ang))
            if batch:
                self._outbox.put(batch)
            if every["camera"] and t + 1e-9 >= camera_due:
                self._camera_frame(t)
                camera_due += 1.0 / self._rates["camera"]
                if camera_due < t:  # rendered in this thread and slower than the camera rate
                    self.diag.count("camera_frames_skipped")
                    camera_due = t + 1.0 / self._rates["camera"]
            elif self._stereo is not None:
                self._collect_frame()
            if n % 20 == 0:
                self._check_fall(t)
            now = time.perf_counter()
            if now - rtf_wall >= 1.0:
                self._rtf = (t - rtf_sim) / (now - rtf_wall)
                rtf_wall, rtf_sim = now, t
                self._status(t)
            if self._real_time:
                ahead = (t - sim0) - (now - wall0)
                if ahead > 0:
                    time.sleep(ahead)
                elif ahead < -0.5:  # far behind: do not try to catch up in a burst
                    wall0, sim0 = now, t
                    self.diag.count("real_time_overruns")

    def _camera_frame(self, t: float) -> None:
        """The pair due at ``t``, rendered of the robot at ``t``.

        Simulated time does not run past a due frame: a renderer still busy with the
        previous pair is waited for (the physics is paced on the rendering), so the pair
        comes at ``camera_rate_hz`` per simulated second whatever the load, and the time
        waited is reported (``camera_wait_s``; the real-time factor shows it). A renderer
        that does not answer within ``RENDER_TIMEOUT_S`` costs this frame
        (``camera_frames_missed``)."""
        stereo = self._stereo
        if stereo is None:
            with self._lock:
                left, right = self.sim.render_stereo()
            self._queue_pair(t, left, right)
            return
        if stereo.busy:
            t0 = time.perf_counter()
            res = self._poll(stereo, RENDER_TIMEOUT_S)
            self._camera_wait_s += time.perf_counter() - t0
            if res is None:
                self.diag.count("camera_frames_missed")
                return
            self._queue_pair(*res)
        with self._lock:
            base, q = self.sim.base_pose(), self.sim.joint_state()[0]
        stereo.request(t, base, q)

    def _collect_frame(self) -> None:
        res = self._poll(self._stereo, 0.0) if self._stereo is not None else None
        if res is not None:
            self._queue_pair(*res)

    @staticmethod
    def _poll(stereo: StereoWorker, timeout_s: float):
        """The pair in flight, or None; None too for a renderer closed meanwhile (a map
        arrived and a new renderer with its world replaced it)."""
        try:
            return stereo.poll(timeout_s=timeout_s)
        except (EOFError, OSError, ValueError):
            return None

    def _queue_pair(self, t: float, left: np.ndarray, right: np.ndarray) -> None:
        """Queue a pair for publishing. While two wait already (the publisher is starved of
        CPU) the physics waits for the publisher, up to ``RENDER_TIMEOUT_S``; then the pair
        is dropped and counted, so the outbox cannot grow without bound."""
        t0 = time.perf_counter()
        if self._pairs_queued.acquire(timeout=RENDER_TIMEOUT_S):
            self._camera_wait_s += time.perf_counter() - t0
            self._outbox.put([("stereo", t, left, right)])
        else:
            self.diag.count("camera_frames_dropped")

    def _publish_loop(self) -> None:
        """Build and publish what the physics thread queued, in its order."""
        handlers = {"clock": lambda t: self.pub_clock.publish(Clock(clock=seconds_to_stamp(t))),
                    "joints": self._publish_joints, "imu": self._publish_imu,
                    "truth": self._publish_ground_truth,
                    "stereo": self._publish_stereo}
        while True:
            batch = self._outbox.get()
            if batch is None:
                return
            for item in batch:
                try:
                    handlers[item[0]](*item[1:])
                except Exception as exc:  # noqa: BLE001 - shutting down, or a bug: say it, keep serving
                    if self._stop.is_set() or not self.context.ok():
                        return
                    self.get_logger().error(f"publishing {item[0]} failed: {type(exc).__name__}: {exc}")
                    self.diag.count("publish_errors")
                finally:
                    if item[0] == "stereo":
                        self._pairs_queued.release()

    def _publish_stereo(self, t: float, left: np.ndarray, right: np.ndarray) -> None:
        stamp = seconds_to_stamp(t)
        for side, img in (("left", left), ("right", right)):
            info = self._camera_info[0 if side == "left" else 1]
            self.pub_img[side].publish(array_to_image(img, "rgb8", stamp=stamp, frame_id=info.header.frame_id))
            info.header.stamp = stamp
            self.pub_info[side].publish(info)
        self.diag.count("camera_frames")
        if self._camera_rate is not None:
            self._camera_rate.done(t)

    # The senses go out as bytes laid out once per frame or joint list (raw_senses: the same
    # messages as joint_state_to_msg, wrench_to_msg and imu_to_msg build, ~500 a simulated
    # second, without a message object each)
    def _layout(self, key: tuple, build):
        layout = self._layouts.get(key)
        if layout is None:
            if len(self._layouts) >= 16:
                self._layouts.clear()
            layout = self._layouts[key] = build()
        return layout

    def _publish_joints(self, r) -> None:
        """The encoders, and the sole wrenches of the same instant."""
        ns = int(round(r.time_s * 1e9))
        names = tuple(r.joint_names)
        joints = self._layout(("joints", names), lambda: raw_senses.JointStateBytes(names))
        self.pub_joints.publish(joints.pack(ns, r.q, r.dq, r.effort))
        for side, w in r.wrenches.items():
            frame = self.sim.model.leg(side).sole_link
            self.pub_wrench[side].publish(
                self._layout(("wrench", frame), lambda f=frame: raw_senses.WrenchBytes(f)).pack(ns, w.force, w.torque))

    def _publish_imu(self, r) -> None:
        cfg = self.walker.sensors.config
        vg = max(cfg.gyro_noise_rad_s ** 2 + cfg.gyro_bias_rad_s ** 2, 1e-12)
        va = max(cfg.accel_noise_m_s2 ** 2 + cfg.accel_bias_m_s2 ** 2, 1e-12)
        # no orientation: the estimator's job
        imu = self._layout(("imu", r.imu.frame, vg, va), lambda: raw_senses.ImuBytes(
            r.imu.frame, angular_velocity_variance=vg, linear_acceleration_variance=va))
        self.pub_imu.publish(imu.pack(int(round(r.time_s * 1e9)), r.imu.angular_velocity, r.imu.linear_acceleration))

    def _publish_ground_truth(self, t: float, T: np.ndarray, lin, ang) -> None:
        R = T[:3, :3]
        v_b, w_b = R.T @ np.asarray(lin), R.T @ np.asarray(ang)  # twist in base_link
        # the true pose in the world; tiny covariances, so consumers do not discard it
        self.pub_truth.publish(odometry_to_msg(
            T[:3, 3], matrix_to_quaternion(R), np.concatenate([v_b, w_b]), frame_id="map", child_frame_id="base_link",
            stamp=seconds_to_stamp(t), pose_variances={0: 1e-6, 7: 1e-6, 35: 1e-6}))

    def _check_fall(self, t: float) -> None:
        with self._lock:
            fell = self.sim.fallen()
            touching = self._obstacle_contacts()
        if touching and not self._touching:
            text = f"the robot touches an obstacle at t = {t:.2f} s ({', '.join(touching)})"
            self.get_logger().warn(text)
            self.diag.count("obstacle_contacts")
            if not self._fell:
                self.diag.warn(text)
            self._contact_text = text
        self._touching = touching
        if fell and not self._fell:
            self._fell = True
            self.get_logger().error(f"the robot fell at t = {t:.2f} s")
            self.diag.error(f"the robot fell at t = {t:.2f} s", fell=True)

    def _obstacle_contacts(self) -> list[str]:
        """Robot links in contact with anything but the floor and itself (walls, boxes)."""
        sim = self.sim
        pts = sim.pb.getContactPoints(bodyA=sim.robot, physicsClientId=sim.client)
        ignore = {sim.robot, sim.world.floor}
        links = {p[3] for p in pts if p[2] not in ignore and p[8] <= 0.0}
        if not links:
            return []
        names = {i: n for n, i in sim._link_index.items()}  # noqa: SLF001
        return sorted(names.get(i, str(i)) for i in links)

    def _status(self, t: float) -> None:
        if self._fell:
            return
        walking = self.ctrl.walking
        if not walking and self._walk_status != "standing":
            self._walk_status = "standing"
            self.diag.ok("standing: plan done")
        level = "warn" if (self._real_time and self._rtf < 0.95) else None
        values = dict(rtf=round(self._rtf, 3), sim_time_s=round(t, 2),
                      walking=walking, steps_remaining=self.ctrl.remaining_steps(),
                      feedback_failures=self.ctrl.feedback_failures, feedback=self.walker.mode)
        behind = []
        if level:
            behind.append(f"running slower than real time (RTF {self._rtf:.2f})")
        if self._camera_rate is not None:
            rate = self._camera_rate.report(t)
            values.update(rate.values)
            values["camera_wait_s"] = round(self._camera_wait_s, 2)
            if not rate.ok:
                behind.append(rate.text)
        if self._touching and self.diag.level in (0, 1):
            # the contact stays the status while it lasts: set once, it would be gone at the
            # next status, before a reader that matched later (or listens once a period) saw it
            self.diag.warn(self._contact_text, **values)
        elif behind and self.diag.level == 0:
            self.diag.warn(f"{self._walk_status}; {'; '.join(behind)}", **values)
        elif self.diag.level in (0, 1):
            self.diag.ok(self._walk_status, **values)
        else:
            self.diag.publish()

    # ---- shutdown ----------------------------------------------------------------------------
    def shutdown(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._outbox.put(None)
        if self._publisher.is_alive():
            self._publisher.join(timeout=5.0)
        if self._stereo is not None:
            self._stereo.close()
            self._stereo = None
        self.sim.close()

    def destroy_node(self) -> None:
        if not self._stop.is_set():
            self.shutdown()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    sys.exit(main())
