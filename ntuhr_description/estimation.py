"""State estimation from the robot's own senses: leg odometry fused with the IMU.

Pure core (numpy; no rclpy, no pybullet). :class:`StateEstimator` turns the torso IMU
(angular velocity, specific force), the joint encoders and the sole contact forces into the
pose of ``base_link`` in ``odom`` and both sole poses:

* **Orientation: an explicit complementary filter on SO(3)** (Mahony, Hamel and Pflimlin,
  "Nonlinear complementary filters on the special orthogonal group", IEEE TAC 2008). The gyro
  is integrated (``R <- R exp((w - b + corrections) dt)``); at low frequency the tilt is pulled
  towards the gravity direction the accelerometer measures (only while the specific force is
  within ``accel_gate`` of g, i.e. no impact) and the yaw towards the yaw the stance foot
  gives through the leg kinematics (the foot is flat and does not turn on the floor); an
  integral term on the same errors estimates the gyro bias (all three axes: the stance foot
  observes the yaw bias). Why not an EKF: the two references are drift-free and the
  kinematics is exact, so a filter with three gains (time constants in seconds, easy to
  reason about) does the job; an EKF would add a noise model to tune for no measured gain.
* **Position: leg odometry.** The stance foot is held where it was when it took the weight;
  ``base_link`` follows from the forward kinematics of the encoders,
  ``p_base = p_sole - R_base p_sole_in_base(q)``, with ``R_base`` from the filter above (the
  IMU is in the torso; the waist joints' encoders turn it into ``base_link``). The stance
  switches to the other foot when its normal force exceeds the stance foot's by
  ``switch_margin_n`` (and ``contact_force_n``): in the double support, after the new foot
  has landed and settled. The new foot's pose is then fixed from the current estimate.

Drift comes from what the model cannot see: a foot that slips or turns on the floor, the
encoders' resolution, the filter's tilt lag while the trunk sways. The odometry frame starts
with the feet's mid-point at the pose the estimator is given (the simulation's start pose,
where it places the feet: odom = map at the start).

Use :meth:`StateEstimator.update` with synchronous samples (the controller's tick), or
:meth:`propagate` per IMU sample and :meth:`correct` per encoder/force sample (the node).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ntuhr_common.geometry import wrap_angle
from ntuhr_common.types import SIDES
from ntuhr_description.robot_model import RobotModel


def cross3(a, b) -> np.ndarray:
    """a x b of two 3-vectors (numpy's cross costs ~20x more on this size)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@dataclass(frozen=True)
class EstimatorConfig:
    """Gains and thresholds of the estimator (see the module docstring).

    tilt_gain : [1/s] pull of roll/pitch towards the accelerometer's gravity direction.
    leg_gain : [1/s] pull of the orientation towards the stance foot's: the held sole is flat
        on the floor, so the encoders' kinematics give the trunk's attitude (``leg_tilt``) and
        its yaw (always).
    leg_tilt : the stance foot corrects roll and pitch too (False: its yaw only, the tilt
        then comes from the accelerometer alone).
    bias_gain : [1/s^2] integral gain of the gyro bias estimate on the stance foot's yaw
        (precise: learnt in ~10 s); tilt_bias_gain : the same on the accelerometer's tilt
        (low: the trunk's sway reads as tilt while walking).
    accel_gate : the accelerometer corrects the tilt only while | |a| - g | < accel_gate * g.
    contact_force_n : [N] a foot carries weight above this normal force.
    switch_margin_n : [N] the stance switches when the other foot carries this much more.
    velocity_time_constant_s : [s] low-pass of the differentiated base velocity.
    gravity_m_s2 : local gravity.
    imu_link : the link the IMU is mounted on (its frame is the IMU frame).
    """

    tilt_gain: float = 0.1
    leg_gain: float = 10.0
    leg_tilt: bool = True
    bias_gain: float = 1.0
    tilt_bias_gain: float = 0.01
    accel_gate: float = 0.2
    contact_force_n: float = 3.0
    switch_margin_n: float = 2.0
    velocity_time_constant_s: float = 0.05
    gravity_m_s2: float = 9.81
    imu_link: str = "torso"

    def __post_init__(self) -> None:
        for name, hi in (("tilt_gain", 100.0), ("leg_gain", 100.0), ("bias_gain", 100.0), ("tilt_bias_gain", 100.0),
                         ("accel_gate", 10.0), ("contact_force_n", 1e4), ("switch_margin_n", 1e4),
                         ("velocity_time_constant_s", 10.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= hi):
                raise ValueError(f"{name} = {v!r} must be finite and lie in 0..{hi}")
        if not (math.isfinite(self.gravity_m_s2) and self.gravity_m_s2 > 0):
            raise ValueError(f"gravity_m_s2 {self.gravity_m_s2} must be positive")
        if not self.imu_link:
            raise ValueError("imu_link must name a link")


@dataclass(frozen=True)
class Estimate:
    """The estimator's output at ``time_s``.

    base_pose : (4, 4) ``base_link`` in ``odom``. twist : (6,) linear [m/s] and angular
    [rad/s] velocity of ``base_link`` in ``base_link``. sole_poses : {side: (4, 4)} in
    ``odom`` (the stance sole as held, the other from the kinematics). stance : the side
    held, or None before the first contact. gyro_bias : (3,) [rad/s] in the IMU frame.
    """

    time_s: float
    base_pose: np.ndarray
    twist: np.ndarray
    sole_poses: dict[str, np.ndarray]
    stance: str | None
    gyro_bias: np.ndarray

    def sole_xy_yaw(self) -> dict[str, tuple[float, float, float]]:
        """{side: (x, y, yaw)} of the soles: the walking controller's feedback form."""
        return {s: (float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0]))
                for s, T in self.sole_poses.items()}


def _exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (Rodrigues)."""
    th = math.sqrt(float(w @ w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-9:
        return np.eye(3) + K
    return np.eye(3) + (math.sin(th) / th) * K + ((1 - math.cos(th)) / (th * th)) * (K @ K)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) of a rotation matrix."""
    c = max(-1.0, min(1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2))
    th = math.acos(c)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return v * (0.5 if th < 1e-6 else th / (2 * math.sin(th)))


def _yaw(R: np.ndarray) -> float:
    return math.atan2(R[1, 0], R[0, 0])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _vector(v: Sequence[float] | np.ndarray, n: int, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{what} has shape {a.shape}, expected ({n},)")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} is not finite: {a.tolist()}")
    return a


class StateEstimator:
    """Leg odometry + IMU complementary filter (see the module docstring).

    Parameters
    ----------
    model : the robot's kinematics (the encoders' forward kinematics).
    config : gains and thresholds.
    start : (x, y, yaw) [m, rad] in ``odom`` of the mid-point of the two soles (and their
        mean heading) at the first sample: the robot starts standing on both feet, the stance
        sole on z = 0.
    """

    def __init__(self, model: RobotModel, config: EstimatorConfig | None = None,
                 start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.model = model
        self.config = config or EstimatorConfig()
        if self.config.imu_link not in model.links:
            raise ValueError(f"IMU link {self.config.imu_link!r} is not a link of {model.name}")
        x, y, yaw = (float(v) for v in start)
        if not all(map(math.isfinite, (x, y, yaw))):
            raise ValueError(f"start pose {start!r} is not finite")
        self._start = (x, y, yaw)
        self._soles = {s: model.leg(s).sole_link for s in SIDES}
        self.reset()

    def reset(self, start: tuple[float, float, float] | None = None) -> None:
        """Forget everything; the next sample starts the odometry at ``start`` (default: the
        constructor's)."""
        if start is not None:
            x, y, yaw = (float(v) for v in start)
            if not all(map(math.isfinite, (x, y, yaw))):
                raise ValueError(f"start pose {start!r} is not finite")
            self._start = (x, y, yaw)
        self._R_imu: np.ndarray | None = None  # IMU frame in odom
        self._bias = np.zeros(3)
        self._t: float | None = None  # time of the last IMU sample
        self._t_legs: float | None = None
        self._accel: np.ndarray | None = None
        self._gyro = np.zeros(3)
        self._stance: str | None = None
        self._held: dict[str, np.ndarray] = {}  # side -> (4, 4) sole pose held in odom
        self._leg_error = np.zeros(3)  # stance foot's orientation vs the estimate (IMU frame)
        self._base = np.eye(4)
        self._soles_T: dict[str, np.ndarray] = {}
        self._vel = np.zeros(3)  # odom frame
        self._R_bi = np.eye(3)  # IMU frame in base_link (waist joints)
        self.stance_switches = 0

    @property
    def initialised(self) -> bool:
        return self._R_imu is not None and self._stance is not None

    # ---- IMU ---------------------------------------------------------------------------------
    def propagate(self, t_s: float, gyro: Sequence[float], accel: Sequence[float]) -> None:
        """One IMU sample at ``t_s`` [s]: gyro (3,) [rad/s], accel (3,) specific force [m/s^2],
        both in the IMU frame."""
        w = _vector(gyro, 3, "angular velocity")
        a = _vector(accel, 3, "linear acceleration")
        if not math.isfinite(t_s):
            raise ValueError(f"sample time {t_s} is not finite")
        cfg = self.config
        if self._R_imu is None:
            self._R_imu = self._initial_orientation(a)
            self._t, self._accel, self._gyro = t_s, a, w
            return
        dt = t_s - self._t
        if dt <= 0:
            if dt < 0:
                raise ValueError(f"IMU sample at {t_s:.6f} s is older than the last one ({self._t:.6f} s)")
            return
        dt = min(dt, 0.1)  # a gap: integrate no more than 0.1 s of a stale rate
        R = self._R_imu
        e_tilt = np.zeros(3)
        e_leg = np.zeros(3)
        g = cfg.gravity_m_s2
        na = float(np.linalg.norm(a))
        if abs(na - g) < cfg.accel_gate * g:
            e_tilt = cross3(a / na, R[2, :])  # measured x predicted "up", in the IMU frame
        if self._stance is not None:
            e_leg = self._leg_error
        self._bias = self._bias - (cfg.tilt_bias_gain * e_tilt + cfg.bias_gain * e_leg) * dt
        e = cfg.tilt_gain * e_tilt + cfg.leg_gain * e_leg
        self._R_imu = R @ _exp_so3((w - self._bias + e) * dt)
        if self._stance is not None:
            self._leg_error = self._leg_error * max(0.0, 1.0 - cfg.leg_gain * dt)  # the part applied
        self._t, self._accel, self._gyro = t_s, a, w

    def _initial_orientation(self, a: np.ndarray) -> np.ndarray:
        """Tilt from gravity; yaw such that ``base_link`` gets the start yaw once the waist
        joints are known (set in :meth:`correct`)."""
        z = a / max(float(np.linalg.norm(a)), 1e-9)  # odom up, in the IMU frame
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        if np.linalg.norm(x) < 1e-6:
            x = np.array([0.0, 1.0, 0.0]) - z[1] * z
        x /= np.linalg.norm(x)
        y = cross3(z, x)
        return np.vstack([x, y, z])  # rows: odom axes in the IMU frame -> R_odom_imu

    # ---- encoders and contacts -----------------------------------------------------------------
    def correct(self, t_s: float, q: Sequence[float] | np.ndarray,
                sole_force_n: Mapping[str, float]) -> Estimate | None:
        """Encoders ``q`` (dof,) [rad] in ``model.joint_names`` order and the soles' normal
        forces {side: N} at ``t_s``: the leg odometry. Returns the estimate (None until the
        first IMU sample)."""
        qv = _vector(q, self.model.dof, "joint positions")
        forces = {}
        for s in SIDES:
            f = float(sole_force_n.get(s, 0.0))
            if not math.isfinite(f):
                raise ValueError(f"{s} sole force {f} is not finite")
            forces[s] = f
        if self._R_imu is None:
            return None
        m, cfg = self.model, self.config
        T_bi = m.link_pose(qv, cfg.imu_link)
        T_bs = {s: m.link_pose(qv, self._soles[s]) for s in SIDES}
        self._R_bi = T_bi[:3, :3]
        if self._stance is None:
            self._initialise(T_bs, forces)
            if self._stance is None:
                return None
        R_wb = self._R_imu @ self._R_bi.T
        s = self._stance
        p = self._held[s][:3, 3] - R_wb @ T_bs[s][:3, 3]
        # stance switch: the other foot carries clearly more
        o = "right" if s == "left" else "left"
        if forces[o] > cfg.contact_force_n and forces[o] > forces[s] + cfg.switch_margin_n:
            T = np.eye(4)
            # its heading through the kinematic chain from the held (flat) stance sole, not
            # from the filter's yaw: the chain does not drift with the gyro bias
            R_kin = self._held[s][:3, :3] @ T_bs[s][:3, :3].T @ T_bs[o][:3, :3]
            T[:3, :3] = _rot_z(_yaw(R_kin))  # the sole is flat on the floor
            T[:3, 3] = p + R_wb @ T_bs[o][:3, 3]
            self._held = {o: T}
            self._stance = s = o
            self.stance_switches += 1
        held = self._held[s]
        # the stance foot's view of the base yaw, for the filter's next propagations
        R_leg = held[:3, :3] @ T_bs[s][:3, :3].T  # base_link in odom, seen from the flat sole
        if cfg.leg_tilt:
            self._leg_error = log_so3(R_wb.T @ R_leg)  # base frame
            self._leg_error = self._R_bi.T @ self._leg_error  # IMU frame
        else:
            self._leg_error = wrap_angle(_yaw(R_leg) - _yaw(R_wb)) * self._R_imu[2, :]
        if self._t_legs is not None and t_s > self._t_legs:
            dt = t_s - self._t_legs
            v = (p - self._base[:3, 3]) / dt
            a = dt / (dt + cfg.velocity_time_constant_s) if cfg.velocity_time_constant_s > 0 else 1.0
            self._vel = self._vel + a * (v - self._vel)
        self._t_legs = t_s
        self._base = np.eye(4)
        self._base[:3, :3], self._base[:3, 3] = R_wb, p
        self._soles_T = {side: (held if side == s else self._base @ T_bs[side]) for side in SIDES}
        return self.estimate()

    def _initialise(self, T_bs: Mapping[str, np.ndarray], forces: Mapping[str, float]) -> None:
        """The first encoder sample with a foot down: the robot stands on both soles, their
        mid-point at the start pose (the frame the footsteps of a plan start from)."""
        cfg = self.config
        down = [s for s in SIDES if forces[s] > cfg.contact_force_n]
        if not down:
            return
        x, y, yaw = self._start
        R_wb = self._R_imu @ self._R_bi.T
        yaw_feet = _yaw(R_wb @ T_bs["left"][:3, :3]) + 0.5 * wrap_angle(
            _yaw(R_wb @ T_bs["right"][:3, :3]) - _yaw(R_wb @ T_bs["left"][:3, :3]))
        self._R_imu = _rot_z(yaw - yaw_feet) @ self._R_imu
        R_wb = self._R_imu @ self._R_bi.T
        p = {s: R_wb @ T_bs[s][:3, 3] for s in SIDES}
        mid = 0.5 * (p["left"] + p["right"])
        stance = max(down, key=lambda s: forces[s])
        base = np.eye(4)
        base[:3, :3] = R_wb
        base[:3, 3] = (x - mid[0], y - mid[1], -p[stance][2])  # the stance sole rests on z = 0
        T = base @ T_bs[stance]
        held = np.eye(4)
        held[:3, :3] = _rot_z(_yaw(T[:3, :3]))
        held[:3, 3] = T[:3, 3]
        self._held = {stance: held}
        self._stance = stance
        self._base = base

    def update(self, t_s: float, gyro: Sequence[float], accel: Sequence[float],
               q: Sequence[float] | np.ndarray, sole_force_n: Mapping[str, float]) -> Estimate | None:
        """One synchronous sample (the controller's tick): :meth:`propagate` then :meth:`correct`."""
        self.propagate(t_s, gyro, accel)
        return self.correct(t_s, q, sole_force_n)

    # ---- checkpoint -------------------------------------------------------------------------
    def state(self) -> dict:
        """Everything the estimator has learnt, as plain JSON-able values (lists, floats,
        strings): :meth:`restore` on an estimator of the same model and config continues
        exactly where this one stands (the state node's crash-safe checkpoint)."""
        def mat(a):
            return None if a is None else np.asarray(a, dtype=float).tolist()

        return {
            "model": self.model.name, "start": list(self._start),
            "R_imu": mat(self._R_imu), "bias": mat(self._bias), "t": self._t, "t_legs": self._t_legs,
            "accel": mat(self._accel), "gyro": mat(self._gyro), "stance": self._stance,
            "held": {s: mat(T) for s, T in self._held.items()}, "leg_error": mat(self._leg_error),
            "base": mat(self._base), "soles": {s: mat(T) for s, T in self._soles_T.items()},
            "vel": mat(self._vel), "R_bi": mat(self._R_bi), "stance_switches": self.stance_switches,
        }

    def restore(self, state: Mapping) -> None:
        """Continue from :meth:`state`'s output. Checked first: a state of another model, a
        wrong shape or a non-finite value raises ValueError and leaves the estimator as it was."""
        def arr(key, shape, value=None, optional=False):
            v = state.get(key) if value is None else value
            if v is None:
                if optional:
                    return None
                raise ValueError(f"checkpoint: {key} is missing")
            a = np.asarray(v, dtype=float)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ValueError(f"checkpoint: {key} is not a finite array of shape {shape}")
            return a

        def time(key):
            v = state.get(key)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"checkpoint: {key} {v!r} is not a finite time")
            return None if v is None else float(v)

        try:
            if state.get("model") != self.model.name:
                raise ValueError(f"checkpoint of model {state.get('model')!r}, this estimator runs {self.model.name!r}")
            stance = state.get("stance")
            if stance not in (None, *SIDES):
                raise ValueError(f"checkpoint: stance {stance!r}")
            held = {s: arr(f"held.{s}", (4, 4), T) for s, T in dict(state.get("held") or {}).items() if s in SIDES}
            if (stance is None) != (not held) or (stance is not None and stance not in held):
                raise ValueError("checkpoint: the held sole does not match the stance")
            soles = {s: arr(f"soles.{s}", (4, 4), T) for s, T in dict(state.get("soles") or {}).items() if s in SIDES}
            start = tuple(float(v) for v in arr("start", (3,)))
            new = dict(R_imu=arr("R_imu", (3, 3), optional=True), bias=arr("bias", (3,)), t=time("t"),
                       t_legs=time("t_legs"), accel=arr("accel", (3,), optional=True), gyro=arr("gyro", (3,)),
                       leg_error=arr("leg_error", (3,)), base=arr("base", (4, 4)), vel=arr("vel", (3,)),
                       R_bi=arr("R_bi", (3, 3)), switches=int(state.get("stance_switches", 0)))
        except (TypeError, AttributeError) as exc:
            raise ValueError(f"checkpoint: malformed ({exc})") from None
        self._start = start
        self._R_imu, self._bias, self._t, self._t_legs = new["R_imu"], new["bias"], new["t"], new["t_legs"]
        self._accel, self._gyro, self._stance, self._held = new["accel"], new["gyro"], stance, held
        self._leg_error, self._base, self._soles_T, self._vel = new["leg_error"], new["base"], soles, new["vel"]
        self._R_bi, self.stance_switches = new["R_bi"], new["switches"]

    @property
    def time_s(self) -> float | None:
        """Time of the last IMU sample (None before any)."""
        return self._t

    # ---- output ------------------------------------------------------------------------------
    def estimate(self) -> Estimate | None:
        if not self.initialised or self._t_legs is None:
            return None
        R = self._base[:3, :3]
        w_b = self._R_bi @ (self._gyro - self._bias)
        return Estimate(
            time_s=float(self._t_legs), base_pose=self._base.copy(),
            twist=np.concatenate([R.T @ self._vel, w_b]),
            sole_poses={s: T.copy() for s, T in self._soles_T.items()},
            stance=self._stance, gyro_bias=self._bias.copy(),
        )


def pose_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(planar position error [m], heading error [rad]) between two (4, 4) poses."""
    e, t = np.asarray(estimate), np.asarray(truth)
    return (float(math.hypot(e[0, 3] - t[0, 3], e[1, 3] - t[1, 3])),
            float(wrap_angle(_yaw(e[:3, :3]) - _yaw(t[:3, :3]))))


