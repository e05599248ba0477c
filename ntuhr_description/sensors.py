"""The senses a real NTUHR-II has, simulated: a torso IMU, joint encoders, sole force sensors.

Pure Python + numpy over a :class:`~ntuhr_description.sim.Simulation` (no rclpy). The
simulation node publishes what :meth:`SimSensors.read` returns on ``/imu``,
``/joint_states`` and ``/{l,r}_sole/wrench``; the walking controller's estimator and the
state node read the same samples. The simulator's own pose of the robot is ground truth
and is kept apart (``/ground_truth/odom``, for scoring only).

* **IMU** (frame ``imu_link`` = the ``torso`` link frame): angular velocity [rad/s] and
  specific force [m/s^2] (acceleration minus gravity, so +9.81 along the frame's up axis
  when still), both in the IMU frame, each with a constant bias drawn once per run from the
  seeded generator and white noise per sample. Both are means over the interval since the
  previous read (the rotation between the two orientations, the difference of the IMU
  point's velocity), as an IMU that integrates internally reports them: instantaneous
  samples of the 1 kHz physics taken at 200 Hz alias the joints' servo jitter (integrated,
  they turned the torso's pitch by 21 degrees in a 10 s walk). No orientation: that is the estimator's job.
* **Encoders**: joint angles quantised to ``encoder_counts_per_rev`` (0: exact) plus
  optional white noise; velocities and efforts as the motors report them.
* **Sole force sensors**: the wrench the floor (or anything but the robot) exerts on each
  foot, in its sole frame (force [N], torque about the sole centre [N m]), from PyBullet's
  contact points (normal and both friction forces), with white noise on the force.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ntuhr_common.geometry import quaternion_to_matrix
from ntuhr_common.types import SIDES
from ntuhr_description.estimation import cross3 as _cross
from ntuhr_description.estimation import log_so3 as _log_so3


@dataclass(frozen=True)
class SensorConfig:
    """Noise, bias and resolution of the simulated sensors (all >= 0).

    gyro_noise_rad_s, accel_noise_m_s2 : white noise std per IMU sample.
    gyro_bias_rad_s, accel_bias_m_s2 : std of the constant per-axis bias drawn at start.
    encoder_counts_per_rev : encoder resolution (4096: a 12-bit magnetic encoder; 0: exact).
    encoder_noise_rad : white noise std on each joint angle.
    force_noise_n : white noise std on each force component of the sole wrenches.
    imu_link : the link the IMU is mounted on (its frame is the IMU frame).
    seed : seeds the biases and the noise (the same seed, the same readings).
    """

    gyro_noise_rad_s: float = 0.002
    gyro_bias_rad_s: float = 0.003
    accel_noise_m_s2: float = 0.03
    accel_bias_m_s2: float = 0.05
    encoder_counts_per_rev: int = 4096
    encoder_noise_rad: float = 0.0
    force_noise_n: float = 0.1
    imu_link: str = "torso"
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("gyro_noise_rad_s", "gyro_bias_rad_s", "accel_noise_m_s2", "accel_bias_m_s2",
                     "encoder_noise_rad", "force_noise_n"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 100):
                raise ValueError(f"{name} = {v!r} must be finite and lie in 0..100")
        if not (0 <= int(self.encoder_counts_per_rev) <= 1 << 24):
            raise ValueError(f"encoder_counts_per_rev {self.encoder_counts_per_rev} must lie in 0..2^24 (0: exact)")
        if not self.imu_link:
            raise ValueError("imu_link must name a link")

    @classmethod
    def ideal(cls, imu_link: str = "torso") -> SensorConfig:
        """No noise, no bias, exact encoders (tests, and a reference in benchmarks)."""
        return cls(0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, imu_link)


@dataclass(frozen=True)
class ImuSample:
    """One IMU reading. angular_velocity (3,) [rad/s], linear_acceleration (3,) [m/s^2]
    (specific force), both in ``frame``."""

    time_s: float
    angular_velocity: np.ndarray
    linear_acceleration: np.ndarray
    frame: str = "torso"


@dataclass(frozen=True)
class Wrench:
    """force (3,) [N] and torque (3,) [N m] about the sole centre, in the sole frame."""

    force: np.ndarray
    torque: np.ndarray


@dataclass(frozen=True)
class SensorReading:
    """Everything the robot senses at ``time_s``: the IMU, the encoders (q, dq, effort in
    ``joint_names`` order [rad, rad/s, N m]) and the sole wrenches {side: Wrench}."""

    time_s: float
    imu: ImuSample
    joint_names: tuple[str, ...]
    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray
    wrenches: dict[str, Wrench] = field(default_factory=dict)


class SimSensors:
    """Reads the simulated sensors of one :class:`~ntuhr_description.sim.Simulation`.

    Call :meth:`read` once per control tick (the IMU's acceleration is averaged over the
    interval since the previous call); :meth:`reset` after the robot was placed anew.
    """

    def __init__(self, sim, config: SensorConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.sim = sim
        self.config = config or SensorConfig()
        cfg = self.config
        self._rng = rng if rng is not None else np.random.default_rng(cfg.seed)
        self._imu = sim.link_index(cfg.imu_link)  # raises UnknownLink
        self._gyro_bias = self._rng.normal(0.0, cfg.gyro_bias_rad_s, 3) if cfg.gyro_bias_rad_s else np.zeros(3)
        self._accel_bias = self._rng.normal(0.0, cfg.accel_bias_m_s2, 3) if cfg.accel_bias_m_s2 else np.zeros(3)
        self._g = np.array([0.0, 0.0, sim.config.gravity_m_s2])
        self.reset()

    @property
    def gyro_bias(self) -> np.ndarray:
        """The run's true gyro bias [rad/s] (for tests of the estimator's bias estimate)."""
        return self._gyro_bias.copy()

    def reset(self) -> None:
        self._last_v: np.ndarray | None = None
        self._last_R = np.eye(3)
        self._last_t = self.sim.time_s

    def _imu_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(R_world_imu (3, 3), linear velocity of the IMU point (3,), angular velocity (3,)),
        world frame."""
        pb, sim = self.sim.pb, self.sim
        if self._imu < 0:
            pos, orn = pb.getBasePositionAndOrientation(sim.robot, physicsClientId=sim.client)
            lin, ang = pb.getBaseVelocity(sim.robot, physicsClientId=sim.client)
            return quaternion_to_matrix(orn), np.asarray(lin), np.asarray(ang)
        st = pb.getLinkState(sim.robot, self._imu, computeLinkVelocity=1, computeForwardKinematics=1,
                             physicsClientId=sim.client)
        w = np.asarray(st[7])
        # PyBullet's link velocity is its centre of mass's; the IMU sits at the link frame
        v = np.asarray(st[6]) + _cross(w, np.asarray(st[4]) - np.asarray(st[0]))
        return quaternion_to_matrix(st[5]), v, w

    def read(self) -> SensorReading:
        cfg, rng, sim = self.config, self._rng, self.sim
        t = sim.time_s
        R, v, w = self._imu_state()
        dt = t - self._last_t
        if self._last_v is not None and dt > 0:
            a = (v - self._last_v) / dt
            gyro = _log_so3(self._last_R.T @ R) / dt
        else:
            a, gyro = np.zeros(3), R.T @ w
        self._last_v, self._last_R, self._last_t = v, R, t
        gyro = gyro + self._gyro_bias
        accel = R.T @ (a + self._g) + self._accel_bias
        if cfg.gyro_noise_rad_s:
            gyro = gyro + rng.normal(0.0, cfg.gyro_noise_rad_s, 3)
        if cfg.accel_noise_m_s2:
            accel = accel + rng.normal(0.0, cfg.accel_noise_m_s2, 3)
        q, dq, tau = sim.joint_state()
        if cfg.encoder_noise_rad:
            q = q + rng.normal(0.0, cfg.encoder_noise_rad, q.shape)
        if cfg.encoder_counts_per_rev:
            lsb = 2 * math.pi / cfg.encoder_counts_per_rev
            q = np.round(q / lsb) * lsb
        return SensorReading(
            time_s=t, imu=ImuSample(t, gyro, accel, cfg.imu_link), joint_names=sim.joint_names,
            q=q, dq=dq, effort=tau, wrenches=self._wrenches(),
        )

    def _wrenches(self) -> dict[str, Wrench]:
        pb, sim, cfg = self.sim.pb, self.sim, self.config
        out = {}
        for side in SIDES:
            T = sim.link_pose(sim.model.leg(side).sole_link)
            R, o = T[:3, :3], T[:3, 3]
            F = np.zeros(3)
            M = np.zeros(3)
            for p in pb.getContactPoints(bodyA=sim.robot, linkIndexA=sim._feet[side],  # noqa: SLF001
                                         physicsClientId=sim.client):
                if p[2] == sim.robot:
                    continue
                # contact normal on B points from B to A (onto the foot): the force on the foot
                f = p[9] * np.asarray(p[7]) + p[10] * np.asarray(p[11]) + p[12] * np.asarray(p[13])
                F += f
                M += _cross(np.asarray(p[5]) - o, f)
            F, M = R.T @ F, R.T @ M
            if cfg.force_noise_n:
                F = F + self._rng.normal(0.0, cfg.force_noise_n, 3)
            out[side] = Wrench(F, M)
        return out
