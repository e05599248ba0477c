"""Forward kinematics, centre of mass and analytic leg IK (ntuhr_description.robot_model)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_description.errors import (
    JointLimitError,
    KinematicsError,
    LegOutOfReach,
    UnknownJoint,
    UnknownLink,
)
from ntuhr_description.robot_model import (
    axis_angle,
    invert,
    matrix_to_rpy,
    ntuhr1,
    ntuhr2,
    pose_xyz_rpy,
    rpy_to_matrix,
    transform,
)

pytestmark = pytest.mark.unit

MODEL = ntuhr2()
SIDES = ("left", "right")


def _within_limits(model, side, q):
    for name, a in zip(model.leg_joint_names(side), q, strict=True):
        j = model.joints[name]
        assert j.lower - 1e-9 <= a <= j.upper + 1e-9, (name, a)


# ---- SE(3) helpers -------------------------------------------------------------------
@given(st.floats(-3, 3), st.floats(-1.5, 1.5), st.floats(-3, 3))
def test_rpy_roundtrip(r, p, y):
    R = rpy_to_matrix(r, p, y)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.allclose(rpy_to_matrix(*matrix_to_rpy(R)), R, atol=1e-9)


def test_axis_angle_matches_rpy_for_principal_axes():
    assert np.allclose(axis_angle(np.array([0, 0, 1.0]), 0.7), rpy_to_matrix(0, 0, 0.7))
    assert np.allclose(axis_angle(np.array([0, 1.0, 0]), -0.4), rpy_to_matrix(0, -0.4, 0))
    T = pose_xyz_rpy(0.1, -0.2, 0.3, 0.2, -0.1, 1.0)
    assert np.allclose(invert(T) @ T, np.eye(4), atol=1e-12)


# ---- forward kinematics ------------------------------------------------------------------
def test_zero_pose_frames():
    F = MODEL.forward_kinematics()
    d = MODEL.dimensions
    # the soles lie base_height below base_link, straight below the hips
    for side, sign in (("l", 1), ("r", -1)):
        assert np.allclose(F[f"{side}_sole"][:3, 3], [0, sign * 0.04, -d.base_height_m])
    assert F["left_camera_link"][1, 3] - F["right_camera_link"][1, 3] == pytest.approx(0.06)
    # optical frame: z forward (x of the camera link), x right (-y), y down (-z)
    Ro = F["left_camera_optical_frame"][:3, :3]
    assert np.allclose(Ro[:, 2], [1, 0, 0]) and np.allclose(Ro[:, 0], [0, -1, 0])
    assert np.allclose(Ro[:, 1], [0, 0, -1])


def test_base_pose_moves_every_frame():
    q = np.random.default_rng(3).uniform(-0.3, 0.3, MODEL.dof)
    base = pose_xyz_rpy(1.0, -2.0, 0.3, 0.1, 0.05, 1.2)
    F0 = MODEL.forward_kinematics(q)
    F1 = MODEL.forward_kinematics(q, base)
    for name in F0:
        assert np.allclose(base @ F0[name], F1[name], atol=1e-12)
    assert np.allclose(MODEL.link_pose(q, "head", base), F1["head"], atol=1e-12)
    com0 = MODEL.center_of_mass(q)
    assert np.allclose(MODEL.center_of_mass(q, base), base[:3, :3] @ com0 + base[:3, 3])


def test_dict_and_vector_joint_input_agree():
    rng = np.random.default_rng(4)
    q = rng.uniform(-0.2, 0.2, MODEL.dof)
    as_dict = MODEL.q_dict(q)
    assert np.allclose(MODEL.q_vector(as_dict), q)
    assert np.allclose(MODEL.link_pose(as_dict, "l_sole"), MODEL.link_pose(q, "l_sole"))


def test_bad_joint_inputs():
    with pytest.raises(UnknownJoint, match="no_such_joint"):
        MODEL.q_vector({"no_such_joint": 0.1})
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        MODEL.q_vector([0.0, 1.0, 2.0])
    with pytest.raises(UnknownLink, match="nose"):
        MODEL.link_pose(None, "nose")


def test_center_of_mass_is_mass_weighted_mean():
    q = np.random.default_rng(5).uniform(-0.4, 0.4, MODEL.dof)
    F = MODEL.forward_kinematics(q)
    acc = sum(lk.mass * (F[n][:3, :3] @ lk.com + F[n][:3, 3]) for n, lk in MODEL.links.items())
    assert np.allclose(MODEL.center_of_mass(q), acc / MODEL.total_mass, atol=1e-12)
    # symmetric robot, symmetric pose: CoM on the sagittal plane
    assert abs(MODEL.center_of_mass(MODEL.standing_posture(0.02))[1]) < 1e-12


# ---- leg IK ------------------------------------------------------------------------------
def _random_leg_angles(draw_fracs, model, side):
    q = []
    for f, name in zip(draw_fracs, model.leg_joint_names(side), strict=True):
        j = model.joints[name]
        lo, hi = max(j.lower, -1.2), min(j.upper, 1.6)
        q.append(lo + f * (hi - lo))
    return np.array(q)


fracs = st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6)


@settings(max_examples=300, deadline=None)
@given(fracs, st.sampled_from(SIDES), st.sampled_from(["ntuhr2", "ntuhr1"]))
def test_ik_inverts_fk(f, side, name):
    """Any pose FK reaches within the limits is reached again by IK (to 1e-9 m / rad)."""
    model = ntuhr2() if name == "ntuhr2" else ntuhr1()
    q = _random_leg_angles(f, model, side)
    if q[3] < 1e-3:  # a straight knee is a singular pose: IK is checked there separately
        q[3] = 1e-3
    T = model.leg_fk(side, q)
    q_ik = model.leg_ik(side, T)
    _within_limits(model, side, q_ik)
    assert np.allclose(model.leg_fk(side, q_ik), T, atol=1e-9)


def _sole_target(leg, dx, dy, lift, roll, pitch, yaw, drop=0.025):
    """A sole pose relative to the straight-leg sole, the pelvis lowered by ``drop``."""
    h = leg.thigh + leg.shank + leg.ankle_height
    return pose_xyz_rpy(leg.hip[0] + dx, leg.hip[1] + dy, leg.hip[2] - h + drop + lift,
                        roll, pitch, yaw)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-0.04, 0.04), st.floats(-0.03, 0.03), st.floats(0.0, 0.035),
    st.floats(-0.15, 0.15), st.floats(-0.15, 0.15), st.floats(-0.35, 0.35), st.sampled_from(SIDES),
)
def test_ik_reaches_walking_poses(dx, dy, lift, roll, pitch, yaw, side):
    """The walking range (steps of +-0.04 m about the hip, 35 mm foot lift, turns of
    0.35 rad, in a 25 mm crouch) is solved exactly and within the limits."""
    T = _sole_target(MODEL.leg(side), dx, dy, lift, roll, pitch, yaw)
    q = MODEL.leg_ik(side, T)
    _within_limits(MODEL, side, q)
    assert np.allclose(MODEL.leg_fk(side, q), T, atol=1e-9)
    assert q[3] > 0  # the knee bends forwards, never backwards


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-0.12, 0.12), st.floats(-0.1, 0.1), st.floats(-0.05, 0.12),
    st.floats(-0.8, 0.8), st.floats(-0.8, 0.8), st.floats(-1.5, 1.5), st.sampled_from(SIDES),
)
def test_ik_either_solves_or_says_why(dx, dy, lift, roll, pitch, yaw, side):
    """Anywhere: an exact in-limit solution, or a reach error, or a limit error naming a
    joint that really lies outside its limits."""
    T = _sole_target(MODEL.leg(side), dx, dy, lift, roll, pitch, yaw)
    try:
        q = MODEL.leg_ik(side, T)
    except LegOutOfReach:
        leg = MODEL.leg(side)
        ankle = T[:3, 3] + T[:3, 2] * leg.ankle_height
        assert np.linalg.norm(leg.hip - ankle) > leg.thigh + leg.shank - 1e-9
        return
    except JointLimitError as exc:
        q = MODEL.leg_ik(side, T, check_limits=False)
        assert np.allclose(MODEL.leg_fk(side, q), T, atol=1e-9)
        j = MODEL.joints[exc.joint]
        assert not (j.lower <= exc.angle <= j.upper)
        return
    _within_limits(MODEL, side, q)
    assert np.allclose(MODEL.leg_fk(side, q), T, atol=1e-9)


def test_straight_leg_is_solved_with_zero_knee():
    for side in SIDES:
        T = MODEL.leg_fk(side, np.zeros(6))
        assert np.allclose(MODEL.leg_ik(side, T), 0.0, atol=1e-6)


def test_ik_matches_whole_body_fk():
    q = MODEL.standing_posture(0.02)
    soles = MODEL.sole_poses(q)
    for side in SIDES:
        names = MODEL.leg_joint_names(side)
        assert np.allclose(MODEL.leg_ik(side, soles[side]), [q[n] for n in names], atol=1e-9)


def test_ik_out_of_reach():
    leg = MODEL.leg("left")
    far = transform(None, leg.hip - [0, 0, leg.thigh + leg.shank + leg.ankle_height + 0.005])
    with pytest.raises(LegOutOfReach, match=r"out of reach: ankle 205\.0 mm .* reaches 200\.0 mm"):
        MODEL.leg_ik("left", far)
    assert issubclass(LegOutOfReach, KinematicsError)


def test_ik_too_close():
    leg = MODEL.leg("right")
    # the ankle point exactly at the hip point
    T = transform(None, leg.hip - [0, 0, leg.ankle_height])
    with pytest.raises(LegOutOfReach, match="too close"):
        MODEL.leg_ik("right", T)


def test_ik_joint_limit():
    leg = MODEL.leg("left")
    h = leg.thigh + leg.shank + leg.ankle_height
    # the sole turned 1.2 rad outwards needs hip yaw beyond its 0.8 rad limit
    T = pose_xyz_rpy(leg.hip[0], leg.hip[1], leg.hip[2] - h + 0.02, 0, 0, 1.2)
    with pytest.raises(JointLimitError, match=r"l_hip_yaw = 1\.200 rad lies outside") as err:
        MODEL.leg_ik("left", T)
    assert err.value.joint == "l_hip_yaw" and err.value.angle == pytest.approx(1.2)
    q = MODEL.leg_ik("left", T, check_limits=False)
    assert np.allclose(MODEL.leg_fk("left", q), T, atol=1e-9)


def test_ik_bad_inputs():
    with pytest.raises(ValueError, match=r"finite \(4, 4\)"):
        MODEL.leg_ik("left", np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="side 'middle'"):
        MODEL.leg_ik("middle", np.eye(4))
    with pytest.raises(ValueError, match=r"shape \(5,\)"):
        MODEL.leg_fk("left", np.zeros(5))


def test_standing_posture():
    for drop in (0.0, 0.01, 0.025):
        q = MODEL.standing_posture(drop)
        soles = MODEL.sole_poses(q)
        for side in SIDES:
            assert soles[side][2, 3] == pytest.approx(-MODEL.dimensions.base_height_m + drop)
            assert np.allclose(soles[side][:3, :3], np.eye(3), atol=1e-12)
        assert q["neck_pitch"] == pytest.approx(math.radians(25))
    with pytest.raises(ValueError, match="pelvis drop -0.01"):
        MODEL.standing_posture(-0.01)


def test_shared_model_cannot_be_mutated_by_a_caller():
    j = MODEL.joints["l_knee"]
    with pytest.raises(ValueError, match="read-only"):
        j.origin[0, 3] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        MODEL.leg("left").hip[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        MODEL.lower[0] = 0.0
    # frames returned by FK are the caller's own
    F = MODEL.forward_kinematics()
    F["l_sole"][0, 3] = 5.0
    assert MODEL.forward_kinematics()["l_sole"][0, 3] == pytest.approx(0.0)
