"""The state node: where the robot is, from its own senses, and its transform tree.

Two jobs in one process (``ntuhr_state``), both thin wrappers of pure cores:

* **State estimation** (:class:`~ntuhr_description.estimation.StateEstimator`: leg odometry
  from the encoders and the sole forces, fused with the torso IMU by a complementary
  filter). Subscribes ``/imu`` (each sample propagates the orientation), ``/joint_states``
  (each message runs the leg odometry, with the latest ``/l_sole/wrench`` and
  ``/r_sole/wrench`` normal forces) and publishes ``/odom`` (nav_msgs/Odometry, ``odom`` ->
  ``base_link``, at ``odom_rate_hz``) and the same transform on ``/tf``. The odometry starts
  with the feet's mid-point at (``start_x``, ``start_y``, ``start_yaw``), the robot's start
  pose in ``map``; map -> odom is the identity (``/tf_static``) until a localiser exists.
* **robot_state_publisher's job** (:mod:`ntuhr_description.transforms`): ``/robot_description``
  (std_msgs/String, transient_local: the URDF), ``/tf_static`` (transient_local: every fixed
  joint, the camera mounts and optical frames, map -> odom) and ``/tf`` for every movable joint
  from ``/joint_states`` (at ``tf_rate_hz``).

``/tf`` and ``/tf_static`` need ``tf2_msgs``, which ``./run`` generates at install time
(``ntuhr_bringup/tf2_msgs_build.py``); without it the node says so once and serves the rest.
The simulation's ``~/reset`` (announced, latched, on ``reset_topic``) starts the estimate again at
the pose it put the robot on. A crash-safe checkpoint of the estimate (:mod:`ntuhr_description.checkpoint`,
in the run's state directory) lets a restarted node continue where the killed one stood.
It never subscribes to ``/ground_truth/odom``. A malformed message is logged, counted on
``/diagnostics`` (``rejected``) and dropped; the node keeps serving.
"""

from __future__ import annotations

import collections
import math
import os
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from geometry_msgs.msg import PoseStamped, TransformStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String

from ntuhr_bringup.conversions import (
    ns_to_stamp,
    stamp_to_ns,
    transform_to_msg,
)
from ntuhr_bringup.runtime import (
    QOS_DEFAULT,
    QOS_LATCHED,
    QOS_STREAM,
    Diagnostics,
    RawBatch,
    config_from_parameters,
    declare_parameters,
    float_range,
    run_node,
)
from ntuhr_bringup.validate import TimeJump
from ntuhr_common.geometry import matrix_to_quaternion
from ntuhr_description import checkpoint, raw_senses
from ntuhr_description.errors import DescriptionError
from ntuhr_description.estimation import EstimatorConfig, StateEstimator
from ntuhr_description.raw_odom import OdometryBytes
from ntuhr_description.raw_tf import TFBytes
from ntuhr_description.robot_model import load_model
from ntuhr_description.transforms import JointTransforms, fixed_transforms

try:  # generated at install time by ./run (ntuhr_bringup/tf2_msgs_build.py)
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the install
    TFMessage = None

# tf2_ros's profiles: /tf reliable volatile depth 100, /tf_static reliable transient_local
QOS_TF = QOS_STREAM
QOS_TF_STATIC = QOS_LATCHED

PARAMETERS = {
    "model": ("ntuhr2", "robot model: installed URDF name (ntuhr2, ntuhr1) or a path", {"read_only": True}),
    "start_x": (0.0, "x [m] in map of the feet's mid-point at the start (the simulation's start_x)",
                {"read_only": True, "floating_point_range": float_range(-1000.0, 1000.0)}),
    "start_y": (0.0, "y [m] in map of the feet's mid-point at the start", {"read_only": True,
                "floating_point_range": float_range(-1000.0, 1000.0)}),
    "start_yaw": (0.0, "heading [rad] in map of the feet at the start", {"read_only": True,
                  "floating_point_range": float_range(-math.pi, math.pi)}),
    "tilt_gain": (0.1, "complementary filter: pull of roll/pitch towards the accelerometer's gravity [1/s]",
                  {"read_only": True, "floating_point_range": float_range(0.0, 100.0)}),
    "leg_gain": (10.0, "complementary filter: pull of the orientation towards the stance foot's (flat sole + encoders) [1/s]",
                 {"read_only": True, "floating_point_range": float_range(0.0, 100.0)}),
    "leg_tilt": (True, "the stance foot corrects roll and pitch too (false: its yaw only)", {"read_only": True}),
    "bias_gain": (1.0, "complementary filter: integral gain of the gyro bias on the stance foot's yaw [1/s^2]",
                  {"read_only": True, "floating_point_range": float_range(0.0, 100.0)}),
    "tilt_bias_gain": (0.01, "complementary filter: integral gain of the gyro bias on the accelerometer's tilt [1/s^2]",
                       {"read_only": True, "floating_point_range": float_range(0.0, 100.0)}),
    "contact_force_n": (3.0, "a foot carries weight above this normal force [N]",
                        {"read_only": True, "floating_point_range": float_range(0.0, 1e4)}),
    "switch_margin_n": (2.0, "the stance switches when the other foot carries this much more [N]",
                        {"read_only": True, "floating_point_range": float_range(0.0, 1e4)}),
    "odom_rate_hz": (50.0, "/odom and odom -> base_link rate [Hz of sim time]",
                     {"read_only": True, "floating_point_range": float_range(1.0, 200.0)}),
    "tf_rate_hz": (50.0, "/tf rate of the movable joints [Hz of sim time] (0: none)",
                   {"read_only": True, "floating_point_range": float_range(0.0, 200.0)}),
    "odom_frame": ("odom", "the odometry frame", {"read_only": True}),
    "base_frame": ("base_link", "the robot's base frame", {"read_only": True}),
    "map_frame": ("map", "the map frame (map -> odom: identity, on /tf_static)", {"read_only": True}),
    "time_jump_tolerance_s": (1.0, "sensor stamps going back by more than this are a new time line (the simulation "
                              "restarted, a bag looped): the estimate starts again from the start pose [s]",
                              {"read_only": True, "floating_point_range": float_range(0.0, 3600.0)}),
    "reset_topic": ("/ntuhr_sim/last_reset", "where the simulation says when and to which pose ~/reset put the robot "
                    "(latched): the estimate starts again there ('': not followed)", {"read_only": True}),
    "checkpoint_dir": ("", "directory of the crash-safe checkpoint of the estimate ('': the run's state directory "
                       "$NTUHR_STATE_DIR that bringup gives, none without it)", {"read_only": True}),
    "checkpoint_period_s": (0.5, "the checkpoint is written every this much sim time (0: never) [s]",
                            {"read_only": True, "floating_point_range": float_range(0.0, 60.0)}),
    "checkpoint_max_age_s": (30.0, "a restarted node continues from a checkpoint at most this much sim time older "
                             "than its first IMU sample [s]",
                             {"read_only": True, "floating_point_range": float_range(0.0, 3600.0)}),
}


class _Layout(NamedTuple):
    """A /joint_states name list mapped onto the model (see :meth:`StateNode._layout`)."""

    msg_idx: np.ndarray  # positions in the message of the model's joints...
    model_idx: np.ndarray  # ...and their indices in the model's joint vector
    frames: JointTransforms  # the movable joints' transforms from the message's positions


class StateNode(Node):
    """``ntuhr_state`` (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("ntuhr_state", **kwargs)
        p = declare_parameters(self, PARAMETERS)
        self.diag = Diagnostics(self, "ntuhr_state: state estimation and transforms")
        try:
            self.model = load_model(p["model"])
        except (DescriptionError, OSError) as exc:
            raise ValueError(f"model {p['model']!r}: {exc}") from None
        config = config_from_parameters(EstimatorConfig, p, ("tilt_gain", "leg_gain", "leg_tilt", "bias_gain",
                                                             "tilt_bias_gain", "contact_force_n", "switch_margin_n"))
        self._est_config = config
        self.est = StateEstimator(self.model, config, start=(p["start_x"], p["start_y"], p["start_yaw"]))
        self._time = TimeJump(float(p["time_jump_tolerance_s"]))
        self._p = p
        self._lock = threading.Lock()
        # encoder samples wait until the IMU and both force sensors have reached their stamp:
        # the sim publishes them together, DDS delivers them in any order, and a stance switch
        # decided on a stale force holds a foot that has already lifted
        self._pending: collections.deque = collections.deque()
        self._forces_at: dict[str, collections.OrderedDict[int, float]] = {
            "left": collections.OrderedDict(), "right": collections.OrderedDict()}
        self._odom_period_ns = int(1e9 / p["odom_rate_hz"])
        self._tf_period_ns = int(1e9 / p["tf_rate_hz"]) if p["tf_rate_hz"] > 0 else 0
        self._next_odom_ns = 0
        self._next_tf_ns = 0
        self._last_imu_ns = -1
        self._reset_ns = -1  # samples stamped up to the simulation's last ~/reset are the old robot's
        self._restored_ns = -1  # the stamp of the checkpoint this node continued from
        self._checkpoint_path, self._checkpoint = self._find_checkpoint(p)
        self._checkpoint_period_ns = int(p["checkpoint_period_s"] * 1e9)
        self._next_checkpoint_ns = 0
        self._layouts: dict[tuple[str, ...], _Layout] = {}
        self._tf_bytes: dict[tuple[tuple[str, str], ...], TFBytes] = {}
        # /odom is laid out once and only its numbers change (50 Hz of sim time; raw_odom);
        # its position uncertainty grows with the distance walked (~0.5 % measured): a fixed,
        # honest order of magnitude rather than a tracked covariance
        self._odom_bytes = OdometryBytes(p["odom_frame"], p["base_frame"],
                                         pose_variances={0: 1e-4, 7: 1e-4, 14: 1e-4, 21: 1e-5, 28: 1e-5, 35: 1e-4})
        self._diag_stance, self._next_diag_ns = None, 0

        self.pub_odom = self.create_publisher(Odometry, "/odom", QOS_DEFAULT)
        self.pub_description = self.create_publisher(String, "/robot_description", QOS_LATCHED)
        self.pub_description.publish(String(data=self.model.urdf_text))
        self.pub_tf = self.pub_tf_static = None
        if TFMessage is not None:
            self.pub_tf = self.create_publisher(TFMessage, "/tf", QOS_TF)
            self.pub_tf_static = self.create_publisher(TFMessage, "/tf_static", QOS_TF_STATIC)
            self._publish_static()
        else:
            self.get_logger().warn("tf2_msgs is not installed (./run generates it at install time; "
                                   "a compiler is needed): no /tf or /tf_static, /odom and "
                                   "/robot_description are served")
        # deep queues: a busy executor must not lose samples (a lost IMU sample is a gap in
        # the orientation, a lost force sample a late stance switch)
        qos_in = QOS_STREAM
        # raw: the few fields used are read from the bytes (raw_senses), not rclpy's message
        # objects; served as a batch: the simulation sends the four together every control
        # tick, and one executor wake-up serves them all (the encoders last: they wait for the
        # IMU and the forces of their stamp)
        self._senses = RawBatch(self)
        self._senses.add(Imu, "/imu", self._on_imu, qos_in)
        for side, topic in (("left", "/l_sole/wrench"), ("right", "/r_sole/wrench")):
            self._senses.add(WrenchStamped, topic, lambda m, s=side: self._on_wrench(s, m), qos_in)
        self._senses.add(JointState, "/joint_states", self._on_joints, qos_in)
        if p["reset_topic"]:
            self.create_subscription(PoseStamped, p["reset_topic"], self._on_reset, QOS_LATCHED)
        self.diag.ok("waiting for /imu, /joint_states and the sole wrenches", tf=TFMessage is not None)

    # ---- checkpoint and reset --------------------------------------------------------------
    def _find_checkpoint(self, p: dict) -> tuple[Path | None, tuple[int, dict] | None]:
        """The checkpoint file of this run (None: none kept) and what it holds, if anything."""
        folder = p["checkpoint_dir"] or os.environ.get("NTUHR_STATE_DIR", "")
        if not folder or p["checkpoint_period_s"] <= 0:
            return None, None
        if not Path(folder).is_dir():
            raise ValueError(f"checkpoint_dir {folder!r} is not a directory")
        path = Path(folder) / checkpoint.FILE_NAME
        try:
            found = checkpoint.read(path)
        except checkpoint.CheckpointError as exc:
            if path.exists():
                self.get_logger().warn(f"{exc}: the estimate starts from the start pose")
            return path, None
        self.get_logger().info(f"checkpoint of {found[0] * 1e-9:.2f} s of sim time found: it is used if the "
                               "first IMU sample belongs to the same simulation run")
        return path, found

    def _resume(self, ns: int) -> None:
        """The first IMU sample of this node: continue from the checkpoint if it belongs to
        this simulation run and is recent (called under the lock)."""
        ckpt_ns, state = self._checkpoint
        self._checkpoint = None
        why = checkpoint.usable(ckpt_ns, ns, self._p["checkpoint_max_age_s"])
        if why is None and ckpt_ns <= self._reset_ns:
            why = "the simulation was reset since"
        if why is None:
            try:
                self.est.restore(state)
                self._restored_ns = ckpt_ns
            except ValueError as exc:
                why = str(exc)
        if why is not None:
            text = f"checkpoint not used ({why}): the estimate starts from the start pose"
        else:
            self.diag.count("checkpoint_restored")
            text = (f"estimate continued from the checkpoint of {ckpt_ns * 1e-9:.2f} s of sim time "
                    f"({(ns - ckpt_ns) * 1e-9:.2f} s ago: motion in between is not in the odometry)")
        self.get_logger().info(text)

    def _save_checkpoint(self, ns: int) -> None:
        """Write the checkpoint when one is due (outside the lock: a file write)."""
        with self._lock:
            if self._checkpoint_path is None or ns < self._next_checkpoint_ns:
                return
            self._next_checkpoint_ns = ns + self._checkpoint_period_ns
            state = self.est.state()
        try:
            checkpoint.write(self._checkpoint_path, ns, state)
        except (OSError, ValueError) as exc:
            self.diag.count("checkpoint_errors")
            self.get_logger().warn(f"checkpoint not written: {exc}", throttle_duration_sec=10.0)

    def _restart_estimate(self, start: tuple[float, float, float]) -> None:
        """A fresh estimator at ``start``; samples waiting for it are dropped (under the lock)."""
        self.est = StateEstimator(self.model, self._est_config, start=start)
        self._pending.clear()
        for f in self._forces_at.values():
            f.clear()
        self._next_odom_ns = self._next_tf_ns = self._next_checkpoint_ns = 0

    def _on_reset(self, msg: PoseStamped) -> None:
        """The simulation's ``~/reset`` put the robot at ``msg.pose`` at ``msg.header.stamp``:
        the estimate starts again there from the samples after that stamp (older ones still on
        their way are the robot before the reset, and dropped)."""
        ns = stamp_to_ns(msg.header.stamp)
        pos, o = msg.pose.position, msg.pose.orientation
        start = (float(pos.x), float(pos.y), 2.0 * math.atan2(float(o.z), float(o.w)))
        if not all(map(math.isfinite, start)):
            self._reject(f"{self._p['reset_topic']} rejected: start pose {start} is not finite")
            return
        start = (start[0], start[1], math.remainder(start[2], 2 * math.pi))
        with self._lock:
            if ns <= self._reset_ns:
                return  # the same event again
            self._reset_ns = ns
            if ns <= self._restored_ns:
                return  # the checkpoint this node continued from is newer: the robot moved on since
            self._restart_estimate(start)
            self._last_imu_ns = max(self._last_imu_ns, ns)
        self.diag.count("resets")
        text = (f"the simulation reset the robot to ({start[0]:.2f}, {start[1]:.2f}, {start[2]:.2f}) at "
                f"{ns * 1e-9:.2f} s: the estimate starts again there")
        self.get_logger().info(text)
        self.diag.ok(text)

    # ---- inputs ----------------------------------------------------------------------------
    def _reject(self, text: str) -> None:
        self.get_logger().warn(text, throttle_duration_sec=2.0)
        self.diag.count("rejected")
        self.diag.warn(text)

    def _check_time(self, ns: int) -> None:
        """An IMU stamp far behind the newest one starts a new time line: the simulation
        restarted (with the robot on its start pose) or a bag looped. Without this every later
        IMU sample would be 'out of order' and the estimate would stand still for good. The
        IMU (200 Hz, one ordered stream) is the estimator's clock: the other senses do not
        decide, since at the turn of the time line their last old samples may still arrive
        after the first new ones (see :meth:`_stale`)."""
        with self._lock:
            if not self._time.update(ns):
                return
            p = self._p
            self._restart_estimate((p["start_x"], p["start_y"], p["start_yaw"]))
            self._checkpoint = None  # of the old time line
            self._last_imu_ns = -1
            self._reset_ns = self._restored_ns = -1
        self.diag.count("time_jumps")
        text = f"time went back to {ns * 1e-9:.2f} s: the estimate starts again from the start pose"
        self.get_logger().warn(text)
        self.diag.warn(text)

    def _stale(self, ns: int) -> bool:
        """A force or encoder sample stamped far ahead of the IMU (one of the old time line's
        last samples, arriving after the new line began) or not after the simulation's last
        ``~/reset`` (the robot before it). Dropped and counted."""
        if self._last_imu_ns >= 0 and ns > self._last_imu_ns + self._time.tolerance_ns:
            self.diag.count("stale_samples")
            return True
        if ns <= self._reset_ns:  # the robot before the simulation's ~/reset
            self.diag.count("pre_reset_samples")
            return True
        return False

    def _on_imu(self, data: bytes) -> None:
        try:
            ns, w, a = raw_senses.imu(data)
        except ValueError as exc:
            self._reject(f"/imu rejected: {exc}")
            return
        self._check_time(ns)
        with self._lock:
            if ns <= self._last_imu_ns:
                self.diag.count("imu_out_of_order" if ns > self._reset_ns else "pre_reset_samples")
                return
            if self._checkpoint is not None:
                self._resume(ns)
            try:
                self.est.propagate(ns * 1e-9, w, a)
            except ValueError as exc:
                self._reject(f"/imu rejected: {exc}")
                return
            if ns - self._last_imu_ns > 20_000_000 and self._last_imu_ns >= 0:
                self.diag.count("imu_gaps")  # more than 20 ms without a sample
            self._last_imu_ns = ns
        self._drain()

    def _on_wrench(self, side: str, data: bytes) -> None:
        try:
            ns, fz = raw_senses.wrench_force_z(data)
        except ValueError as exc:
            self._reject(f"/{side[0]}_sole/wrench rejected: {exc}")
            return
        if not math.isfinite(fz):
            self._reject(f"/{side[0]}_sole/wrench rejected: force.z {fz} is not finite")
            return
        if self._stale(ns):
            return
        with self._lock:
            f = self._forces_at[side]
            f[ns] = fz
            while len(f) > 200:
                f.popitem(last=False)
        self._drain()

    def _force_at(self, side: str, ns: int) -> float:
        """The force sample of stamp ``ns``, else the newest before it (0 before any)."""
        f = self._forces_at[side]
        if ns in f:
            return f[ns]
        older = [t for t in f if t <= ns]
        return f[older[-1]] if older else 0.0

    def _drain(self) -> None:
        """Run the leg odometry on every pending encoder sample the IMU and both force sensors
        have caught up with (the oldest anyway once 50 wait: a sensor that stays silent)."""
        while True:
            with self._lock:
                if not self._pending:
                    return
                ns = self._pending[0][0]
                caught_up = self._last_imu_ns >= ns and all(
                    f and next(reversed(f)) >= ns for f in self._forces_at.values())
                if not caught_up and len(self._pending) < 50:
                    return
                if not caught_up:
                    self.diag.count("unsynchronised_samples")
                ns, layout, pos, q = self._pending.popleft()
                forces = {s: self._force_at(s, ns) for s in ("left", "right")}
                try:
                    est = self.est.correct(ns * 1e-9, q, forces)
                except ValueError as exc:
                    self._reject(f"/joint_states rejected: {exc}")
                    continue
            self._publish(ns, layout, pos, est)
            if est is not None:
                self._save_checkpoint(ns)

    def _layout(self, names: Sequence[str]) -> _Layout | str:
        """How a /joint_states message that lists ``names`` maps onto the model (cached: the
        simulation sends the same list every time), or why it cannot be used."""
        key = tuple(names)
        layout = self._layouts.get(key)
        if layout is not None:
            return layout
        index = self.model.index
        msg_idx = [k for k, n in enumerate(key) if n in index]
        model_idx = [index[key[k]] for k in msg_idx]
        missing = sorted(set(range(self.model.dof)) - set(model_idx))
        if missing:
            names_missing = [self.model.joint_names[i] for i in missing]
            return f"no position for {names_missing[:4]}{'...' if len(names_missing) > 4 else ''}"
        frames = JointTransforms(self.model, key)
        if len(self._layouts) >= 8:  # a publisher that changes its list every time: keep a few
            self._layouts.clear()
        layout = _Layout(np.array(msg_idx, dtype=np.intp), np.array(model_idx, dtype=np.intp), frames)
        self._layouts[key] = layout
        return layout

    def _on_joints(self, data: bytes) -> None:
        try:
            ns, names, pos = raw_senses.joint_state(data)
        except ValueError as exc:
            self._reject(f"/joint_states rejected: {exc}")
            return
        if self._stale(ns):
            return
        if len(names) != len(pos):
            self._reject(f"/joint_states rejected: {len(names)} names but {len(pos)} positions")
            return
        layout = self._layout(names)
        if isinstance(layout, str):
            self._reject(f"/joint_states rejected: {layout}")
            return
        q = np.empty(self.model.dof)
        q[layout.model_idx] = pos[layout.msg_idx]
        if np.isnan(q).any():
            names = [self.model.joint_names[i] for i in np.flatnonzero(np.isnan(q))]
            self._reject(f"/joint_states rejected: no position for {names[:4]}{'...' if len(names) > 4 else ''}")
            return
        with self._lock:
            self._pending.append((ns, layout, pos, q))
        self._drain()

    def _publish(self, ns: int, layout: _Layout, pos: np.ndarray, est) -> None:
        frames: list[tuple[str, str]] = []
        numbers: list[list[float]] = []
        if est is not None and ns >= self._next_odom_ns:
            self._next_odom_ns = ns + self._odom_period_ns
            self._publish_odom(est, ns)
            frames.append((self._p["odom_frame"], self._p["base_frame"]))
            numbers.append([*est.base_pose[:3, 3].tolist(), *matrix_to_quaternion(est.base_pose[:3, :3])])
            # the status when the stance changes, its values at most once a second of sim
            # time (the diagnostics timer republishes them every second anyway)
            if est.stance != self._diag_stance or ns >= self._next_diag_ns:
                self._diag_stance, self._next_diag_ns = est.stance, ns + 1_000_000_000
                self.diag.ok("estimating", stance=est.stance, x=round(float(est.base_pose[0, 3]), 3),
                             y=round(float(est.base_pose[1, 3]), 3), stance_switches=self.est.stance_switches)
        if self.pub_tf is not None and self._tf_period_ns and ns >= self._next_tf_ns:
            self._next_tf_ns = ns + self._tf_period_ns
            try:
                t, quat = layout.frames(pos)
            except ValueError as exc:
                self._reject(f"/joint_states: no joint transforms: {exc}")
            else:
                frames += zip(layout.frames.parents, layout.frames.children, strict=True)
                numbers += np.hstack([t, quat]).tolist()
        if frames and self.pub_tf is not None:
            key = tuple(frames)
            tf = self._tf_bytes.get(key)
            if tf is None:
                if len(self._tf_bytes) >= 16:
                    self._tf_bytes.clear()
                tf = self._tf_bytes[key] = TFBytes(key)
            self.pub_tf.publish(tf.pack(ns, numbers))

    # ---- outputs ---------------------------------------------------------------------------
    # What is published at 50 Hz costs little: /tf and /odom go out as bytes filled into a
    # fixed layout (raw_tf, raw_odom: rclpy's conversion of 25 TransformStamped took ~0.4 ms
    # a message)
    @staticmethod
    def _transform(parent: str, child: str, T: np.ndarray, stamp) -> TransformStamped:
        return transform_to_msg(parent, child, T[:3, 3], matrix_to_quaternion(T[:3, :3]), stamp)

    def _publish_static(self) -> None:
        stamp = ns_to_stamp(0)
        ts = [self._transform(a, b, T, stamp) for a, b, T in fixed_transforms(self.model)]
        ts.append(self._transform(self._p["map_frame"], self._p["odom_frame"], np.eye(4), stamp))
        self.pub_tf_static.publish(TFMessage(transforms=ts))

    def _publish_odom(self, est, ns: int) -> None:
        T = est.base_pose
        self.pub_odom.publish(self._odom_bytes.pack(ns, T[:3, 3].tolist(), matrix_to_quaternion(T[:3, :3]),
                                                    np.asarray(est.twist, dtype=float).tolist()))


def main(args: Sequence[str] | None = None) -> int:
    return run_node(StateNode, args)


if __name__ == "__main__":
    sys.exit(main())
