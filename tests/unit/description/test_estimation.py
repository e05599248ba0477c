"""The state estimator on synthetic data: a kinematic walk of the controller's own plan (the
truth is the plan's pelvis), a robot standing on a biased gyro, and bad inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_description.estimation import EstimatorConfig, StateEstimator, pose_error
from ntuhr_description.gait import DOUBLE_SUPPORT
from ntuhr_description.robot_model import load_model, pose_xyz_rpy
from ntuhr_description.walking import WalkingController, scripted_footsteps

pytestmark = pytest.mark.unit

G = 9.81
WEIGHT_N = 17.7


@pytest.fixture(scope="module")
def model():
    return load_model("ntuhr2")


@pytest.fixture(scope="module")
def plan(model):
    ctrl = WalkingController(model)
    return ctrl, ctrl.plan(scripted_footsteps(ctrl.feet, 12, length_m=0.06, turn_rad=0.1))


def _synthetic_walk(model, ctrl, plan, rng, gyro_bias=(0.0, 0.0, 0.0), gyro_noise=0.0):
    """Per tick: (t, gyro, accel, q, forces, true base pose) of a robot that follows the plan
    exactly (the truth is the plan's pelvis, upright)."""
    dt = ctrl.dt_s
    gyro_bias = np.asarray(gyro_bias, dtype=float)
    P = plan.pelvis
    T = [pose_xyz_rpy(p[0], p[1], p[2], 0.0, 0.0, p[3]) for p in P]
    qs = [ctrl.joint_vector(legs) for legs in plan.leg_targets]
    imu = [Tb @ model.link_pose(q, "torso") for Tb, q in zip(T, qs, strict=True)]
    # one second standing still on the first tick's posture first: the estimator starts at rest
    R0 = imu[0][:3, :3]
    out = [((k - 200) * dt, gyro_bias + rng.normal(0.0, gyro_noise, 3), R0.T @ [0.0, 0.0, G], qs[0],
            {"left": WEIGHT_N / 2, "right": WEIGHT_N / 2}, T[0]) for k in range(200)]
    for k in range(2, len(T)):
        R0, R1 = imu[k - 1][:3, :3], imu[k][:3, :3]
        dR = R0.T @ R1
        w = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (2 * dt)
        a = (imu[k][:3, 3] - 2 * imu[k - 1][:3, 3] + imu[k - 2][:3, 3]) / dt**2
        accel = R1.T @ (a + [0.0, 0.0, G])
        gyro = w + gyro_bias + rng.normal(0.0, gyro_noise, 3)
        code = int(plan.pattern.support[k])
        if code == DOUBLE_SUPPORT:
            # the weight moves across the double support
            i = np.flatnonzero(plan.pattern.step_index == plan.pattern.step_index[k])
            ds = i[plan.pattern.support[i] == DOUBLE_SUPPORT]
            b = (k - ds[0] + 1) / (len(ds) + 1)
            nxt = plan.steps[int(plan.pattern.step_index[k])].side if int(plan.pattern.step_index[k]) < len(plan.steps) else "left"
            stance_next = "right" if nxt == "left" else "left"
            f = {stance_next: WEIGHT_N * b, nxt if nxt != stance_next else "left": WEIGHT_N * (1 - b)}
            forces = {"left": f.get("left", 0.0), "right": f.get("right", 0.0)}
        else:
            forces = {"left": WEIGHT_N if code == 1 else 0.0, "right": WEIGHT_N if code == 2 else 0.0}
        out.append((k * dt, gyro, accel, qs[k], forces, T[k]))
    return out


def _start(ctrl):
    f = ctrl.feet
    return ((f["left"].x + f["right"].x) / 2, (f["left"].y + f["right"].y) / 2, f["left"].yaw)


def test_leg_odometry_follows_an_exact_walk(model, plan):
    ctrl, p = plan
    est = StateEstimator(model, start=_start(ctrl))
    samples = _synthetic_walk(model, ctrl, p, np.random.default_rng(0))
    worst = 0.0
    for t, gyro, accel, q, forces, truth in samples:
        e = est.update(t, gyro, accel, q, forces)
        if e is not None:
            pos, yaw = pose_error(e.base_pose, truth)
            worst = max(worst, pos)
            assert abs(yaw) < math.radians(0.05)
    assert est.stance_switches >= 12  # one per step at least
    assert worst < 1.5e-3  # [m] along 0.7 m on an arc (the tilt filter sees the sway)


def test_stance_sole_is_held_while_it_carries_the_weight(model, plan):
    ctrl, p = plan
    est = StateEstimator(model, start=_start(ctrl))
    held: dict[str, np.ndarray] = {}
    for t, gyro, accel, q, forces, _ in _synthetic_walk(model, ctrl, p, np.random.default_rng(0)):
        e = est.update(t, gyro, accel, q, forces)
        if e is None:
            continue
        T = e.sole_poses[e.stance]
        if e.stance in held and held[e.stance] is not None:
            assert np.array_equal(T, held[e.stance])
        held = {e.stance: T}


def test_gyro_bias_is_learnt_and_cancelled_by_the_stance_foot(model, plan):
    ctrl, p = plan
    bias = np.array([0.004, -0.003, 0.006])  # [rad/s]
    plain = StateEstimator(model, EstimatorConfig(leg_gain=0.0, bias_gain=0.0, tilt_gain=0.0), start=_start(ctrl))
    fused = StateEstimator(model, start=_start(ctrl))
    samples = _synthetic_walk(model, ctrl, p, np.random.default_rng(1), gyro_bias=bias, gyro_noise=0.002)
    for t, gyro, accel, q, forces, _ in samples:
        a = plain.update(t, gyro, accel, q, forces)
        b = fused.update(t, gyro, accel, q, forces)
    truth = samples[-1][5]
    yaw_plain = abs(pose_error(a.base_pose, truth)[1])
    pos_fused, yaw_fused = pose_error(b.base_pose, truth)
    assert yaw_plain > math.radians(1.0)  # the gyro alone: 0.006 rad/s over the walk
    assert abs(yaw_fused) < math.radians(0.15)
    assert pos_fused < 0.005
    assert abs(b.gyro_bias[2] - bias[2]) < 0.5 * abs(bias[2])


def test_standing_still_stays_put(model):
    ctrl = WalkingController(model)
    q = ctrl.joint_vector()
    est = StateEstimator(model, start=(0.2, -0.1, 0.3))
    rng = np.random.default_rng(2)
    bias = np.array([0.002, 0.002, -0.003])
    R = (np.eye(4) @ model.link_pose(q, "torso"))[:3, :3]
    for k in range(2000):  # 10 s at 200 Hz
        e = est.update(k * 0.005, bias + rng.normal(0, 0.002, 3), R.T @ [0, 0, G] + rng.normal(0, 0.03, 3), q,
                       {"left": 8.8, "right": 8.9})
    feet = e.sole_xy_yaw()
    mid = ((feet["left"][0] + feet["right"][0]) / 2, (feet["left"][1] + feet["right"][1]) / 2)
    assert mid == pytest.approx((0.2, -0.1), abs=1e-3)
    assert feet["left"][2] == pytest.approx(0.3, abs=math.radians(0.1))
    assert min(T[2, 3] for T in e.sole_poses.values()) == pytest.approx(0.0, abs=1e-3)


def test_no_estimate_before_the_first_contact(model):
    ctrl = WalkingController(model)
    est = StateEstimator(model)
    assert est.update(0.0, [0, 0, 0], [0, 0, G], ctrl.joint_vector(), {"left": 0.0, "right": 0.0}) is None
    assert est.estimate() is None


@pytest.mark.parametrize("gyro, accel, q_len, forces, match", [
    ([0, 0, math.nan], [0, 0, G], None, {}, "angular velocity is not finite"),
    ([0, 0], [0, 0, G], None, {}, r"angular velocity has shape \(2,\)"),
    ([0, 0, 0], [0, math.inf, G], None, {}, "linear acceleration is not finite"),
    ([0, 0, 0], [0, 0, G], 5, {}, r"joint positions has shape \(5,\)"),
    ([0, 0, 0], [0, 0, G], None, {"left": math.nan}, "left sole force nan is not finite"),
])
def test_bad_input_is_refused_with_the_reason(model, gyro, accel, q_len, forces, match):
    est = StateEstimator(model)
    q = np.zeros(q_len if q_len is not None else model.dof)
    with pytest.raises(ValueError, match=match):
        est.update(0.0, gyro, accel, q, forces)


def test_imu_time_going_back_is_refused(model):
    est = StateEstimator(model)
    est.propagate(1.0, [0, 0, 0], [0, 0, G])
    est.propagate(1.005, [0, 0, 0], [0, 0, G])
    with pytest.raises(ValueError, match="older than the last one"):
        est.propagate(1.0, [0, 0, 0], [0, 0, G])


@pytest.mark.parametrize("kw, match", [
    ({"tilt_gain": -1.0}, "tilt_gain"), ({"leg_gain": math.nan}, "leg_gain"),
    ({"gravity_m_s2": 0.0}, "gravity_m_s2"), ({"imu_link": ""}, "imu_link"),
])
def test_config_checks_itself(kw, match):
    with pytest.raises(ValueError, match=match):
        EstimatorConfig(**kw)


def test_unknown_imu_link_is_refused(model):
    with pytest.raises(ValueError, match="IMU link 'chest'"):
        StateEstimator(model, EstimatorConfig(imu_link="chest"))
