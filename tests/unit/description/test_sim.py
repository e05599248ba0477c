"""The PyBullet simulation (ntuhr_description.sim), checked against the model core."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from ntuhr_description.errors import SimulationError, UnknownJoint, UnknownLink
from ntuhr_description.robot_model import pose_xyz_rpy
from ntuhr_description.world import Box

pytestmark = pytest.mark.unit
import cv2  # noqa: E402

import ntuhr_description.sim as sim_mod  # noqa: E402

Simulation, SimConfig, CameraConfig = sim_mod.Simulation, sim_mod.SimConfig, sim_mod.CameraConfig

G = 9.81


@pytest.fixture(scope="module")
def stood():
    """A simulation standing for 1 s in a slight crouch."""
    with Simulation() as sim:
        sim.reset_pose(pelvis_drop_m=0.02)
        sim.step(1000)
        yield sim


def test_standing_is_stable_and_carries_the_weight(stood):
    sim = stood
    st = sim.state()
    assert st.time_s == pytest.approx(1.0)
    assert not sim.fallen()
    assert st.sole_contact == {"left": True, "right": True}
    assert sum(st.sole_force_n.values()) == pytest.approx(sim.total_mass() * G, rel=0.05)
    assert sim.self_contacts() == []
    # pelvis at the commanded crouch height, barely moved sideways
    assert st.base_pose[2, 3] == pytest.approx(sim.standing_height(0.02), abs=0.005)
    assert np.abs(st.base_pose[:2, 3]).max() < 0.005
    assert np.abs(st.dq).max() < 0.05


def test_state_matches_model_fk_and_com(stood):
    """Sole poses and CoM reported by PyBullet equal the model's FK of the measured state."""
    sim = stood
    st = sim.state()
    model_soles = sim.model.sole_poses(st.q, st.base_pose)
    for side in ("left", "right"):
        assert np.allclose(st.sole_poses[side], model_soles[side], atol=1e-5)
        # the sole lies on the floor, flat
        assert st.sole_poses[side][2, 3] == pytest.approx(0.0, abs=2e-3)
        assert st.sole_poses[side][2, 2] > 0.999
    assert np.allclose(sim.center_of_mass(), sim.model.center_of_mass(st.q, st.base_pose),
                       atol=1e-5)
    assert sim.total_mass() == pytest.approx(sim.model.total_mass)


def test_every_link_pose_matches_model_fk():
    rng = np.random.default_rng(7)
    with Simulation() as sim:
        q = sim.model.clamp(rng.uniform(-0.5, 0.5, sim.model.dof))
        sim.reset_pose(1.0, -0.5, 0.7, q=q, clearance_m=0.05)
        base = sim.base_pose()
        assert np.allclose(base[:3, :3], pose_xyz_rpy(0, 0, 0, 0, 0, 0.7)[:3, :3], atol=1e-6)
        F = sim.model.forward_kinematics(q, base)
        for link in sim.model.links:
            assert np.allclose(sim.link_pose(link), F[link], atol=1e-6), link
        with pytest.raises(UnknownLink, match="'nose'"):
            sim.link_pose("nose")


def test_position_control_tracks_and_clips_targets():
    with Simulation() as sim:
        sim.reset_pose(pelvis_drop_m=0.02)
        clipped = sim.set_joint_targets({"l_shoulder_roll": 0.3, "neck_yaw": 9.0})
        assert clipped == ["neck_yaw"]
        assert sim.joint_targets[sim.model.index["neck_yaw"]] == pytest.approx(1.6)
        sim.step(800)
        q = sim.state().joint_positions()
        assert q["l_shoulder_roll"] == pytest.approx(0.3, abs=0.02)
        assert q["neck_yaw"] == pytest.approx(1.6, abs=0.03)
        assert not sim.fallen()


def test_bad_joint_commands_are_refused_without_changing_targets():
    with Simulation() as sim:
        before = sim.joint_targets
        with pytest.raises(UnknownJoint, match="'l_wing'"):
            sim.set_joint_targets({"l_wing": 0.1})
        with pytest.raises(ValueError, match=r"not finite for \['l_knee'\]"):
            sim.set_joint_targets({"l_knee": float("nan")})
        with pytest.raises(ValueError, match=r"shape \(3,\)"):
            sim.set_joint_targets(np.zeros(3))
        assert np.array_equal(sim.joint_targets, before)
        with pytest.raises(SimulationError, match="outside the joint limits"):
            sim.reset_pose(q={"l_knee": -1.0})
        with pytest.raises(ValueError, match="position_gain 2"):
            sim.set_gains(position_gain=2)
        with pytest.raises(ValueError, match="step count -1"):
            sim.step(-1)


def test_config_validation():
    with pytest.raises(ValueError, match="time_step_s 0.5"):
        SimConfig(time_step_s=0.5)
    with pytest.raises(ValueError, match="foot_friction -1"):
        SimConfig(foot_friction=-1)
    with pytest.raises(ValueError, match="image size 8x240"):
        CameraConfig(width=8)
    assert SimConfig().kp == pytest.approx(0.08)
    assert SimConfig(time_step_s=1 / 240).kp == pytest.approx(0.08 * 1000 / 240)


def test_simulations_are_independent_and_deterministic():
    with Simulation() as a, Simulation() as b:
        assert a.client != b.client
        a.reset_pose(pelvis_drop_m=0.02)
        b.reset_pose(pelvis_drop_m=0.02)
        a.set_joint_targets({"l_shoulder_pitch": -0.5})
        b.set_joint_targets({"l_shoulder_pitch": -0.5})
        a.step(300)
        assert b.time_s == 0.0  # stepping one leaves the other alone
        b.step(300)
        sa, sb = a.state(), b.state()
        assert np.array_equal(sa.q, sb.q) and np.array_equal(sa.base_pose, sb.base_pose)


def test_mass_scaling_and_fall_detection():
    with Simulation() as sim:
        m0 = sim.total_mass()
        torso = sim.model.links["torso"].mass
        sim.scale_link_mass("torso", 1.2)
        assert sim.total_mass() == pytest.approx(m0 + 0.2 * torso)
        with pytest.raises(ValueError, match="mass factor 0"):
            sim.scale_link_mass("torso", 0)
        assert not sim.fallen()
        # lying on its back
        pos = sim.base_pose()[:3, 3]
        sim.pb.resetBasePositionAndOrientation(
            sim.robot, [pos[0], pos[1], 0.05], [0, -np.sin(0.75), 0, np.cos(0.75)],
            physicsClientId=sim.client,
        )
        assert sim.fallen()


def test_self_collision_between_the_legs():
    """Feet crossing each other collide (self-collision is on), they do not pass through."""
    with Simulation() as sim:
        q = sim.model.standing_posture(0.03)
        q["l_hip_roll"] = -0.45  # both legs swung inwards: the feet cross
        q["r_hip_roll"] = 0.45
        sim.reset_pose(q=q, clearance_m=0.05)
        sim.pb.performCollisionDetection(physicsClientId=sim.client)
        pairs = sim.self_contacts()
        assert any("foot" in a or "foot" in b or "shank" in a for a, b in pairs), pairs
        # no link starts in contact with another in the zero pose or the standing posture
        for q0 in (None, sim.model.standing_posture(0.0)):
            sim.reset_pose(q=q0 if q0 is not None else np.zeros(sim.model.dof),
                           clearance_m=0.05)
            sim.pb.performCollisionDetection(physicsClientId=sim.client)
            assert sim.self_contacts() == []
    with Simulation(SimConfig(self_collision=False)) as sim:
        sim.reset_pose(q=q, clearance_m=0.05)
        sim.pb.performCollisionDetection(physicsClientId=sim.client)
        assert sim.self_contacts() == []


# ---- cameras ------------------------------------------------------------------------------------
def test_camera_info_matches_the_robot_numbers():
    with Simulation() as sim:
        info = sim.camera_info()
    assert (info.width, info.height) == (320, 240)
    assert info.fx == pytest.approx(277.13, abs=0.01) and info.fy == pytest.approx(info.fx)
    assert (info.cx, info.cy) == (159.5, 119.5)
    assert info.baseline_m == pytest.approx(0.06)
    assert info.P_right[0, 3] == pytest.approx(-info.fx * 0.06)
    assert info.left_frame == "left_camera_optical_frame"
    assert np.array_equal(info.D, np.zeros(5)) and np.array_equal(info.R, np.eye(3))
    # a point 1 m ahead, 0.1 m right, projects with P_left / P_right 16.6 px apart
    X = np.array([0.1, 0.0, 1.0, 1.0])
    ul = info.P_left @ X
    X_right = X - np.array([info.baseline_m, 0, 0, 0])  # the point in the right optical frame
    assert (ul[0] / ul[2] - (info.P_right @ X)[0] / (info.P_right @ X)[2]) == pytest.approx(
        info.disparity_px(1.0))
    assert (info.K @ X_right[:3])[0] == pytest.approx((info.P_right @ X)[0])


def test_stereo_pair_shows_disparity_of_the_baseline():
    """A textured box 0.6 m in front: SGBM disparity = fx * B / Z, and the depth is true."""
    with Simulation() as sim:
        sim.reset_pose(q=sim.model.standing_posture(0.0, neck_pitch_rad=0.0))
        left_T, right_T = sim.camera_poses()
        assert np.linalg.norm(left_T[:3, 3] - right_T[:3, 3]) == pytest.approx(0.06, abs=1e-6)
        z_face = 0.6
        sim.add_box(Box((left_T[0, 3] + z_face + 0.05, 0.0, 0.3), (0.1, 1.2, 0.6)),
                    rng=np.random.default_rng(3))
        left, right = sim.render_stereo()
        depth = sim.render_depth("left")
        info = sim.camera_info()
    assert left.shape == right.shape == (240, 320, 3) and left.dtype == np.uint8
    assert not np.array_equal(left, right)
    centre = depth[80:160, 100:220]
    assert np.allclose(centre, z_face, atol=2e-3)  # the box face, straight ahead
    gl, gr = (cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) for x in (left, right))
    sgbm = cv2.StereoSGBM_create(0, 64, 7, P1=8 * 49, P2=32 * 49, uniquenessRatio=5)
    disp = sgbm.compute(gl, gr).astype(np.float32) / 16
    roi = disp[80:160, 100:220]
    valid = roi > 0
    assert valid.mean() > 0.8  # the texture gives the matcher something everywhere
    expected = info.disparity_px(z_face)  # 27.7 px
    assert np.median(roi[valid]) == pytest.approx(expected, abs=1.0)


def test_head_cameras_look_down_at_the_floor_when_standing():
    with Simulation() as sim:
        sim.reset_pose()
        T = sim.camera_poses()[0]
        # camera x axis tilted 25 deg below the horizon, camera ~0.42 m up
        assert np.degrees(np.arcsin(-T[2, 0])) == pytest.approx(25.0, abs=0.1)
        assert T[2, 3] == pytest.approx(0.42, abs=0.006)
        depth = sim.render_depth("left")
    # the image centre ray meets the floor at height / sin(25 deg) along the optical axis
    expected = T[2, 3] / np.sin(np.radians(25.0))
    assert depth[119:121, 159:161].mean() == pytest.approx(expected, rel=0.01)


def test_sim_imports_no_middleware():
    pkg = Path(__file__).resolve().parents[3] / "ntuhr_description"
    for mod in ("sim.py", "world.py"):
        tree = ast.parse((pkg / mod).read_text())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not any(n.startswith("rclpy") or n.endswith("_msgs") for n in names)


def test_kinematic_mirror_renders_the_same_images():
    """A second simulation posed with set_kinematic_state draws what the first one sees."""
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    with Simulation(rng=rng_a) as a, Simulation(rng=rng_b) as b:
        for sim in (a, b):
            sim.add_box(Box((0.8, 0.1, 0.2), (0.2, 0.4, 0.4)))
        a.reset_pose(pelvis_drop_m=0.02)
        a.set_joint_targets({"neck_yaw": 0.3})
        a.step(300)
        st = a.state()
        b.set_kinematic_state(st.base_pose, st.q)
        assert np.allclose(b.base_pose(), st.base_pose, atol=1e-9)
        la, ra = a.render_stereo()
        lb, rb = b.render_stereo()
        assert np.array_equal(la, lb) and np.array_equal(ra, rb)
        with pytest.raises(ValueError, match="finite"):
            b.set_kinematic_state(np.full((4, 4), np.nan), st.q)
        with pytest.raises(UnknownJoint, match="'tail'"):
            b.joint_index("tail")


def test_push_moves_the_robot_for_its_duration_only():
    with Simulation(SimConfig(gravity_m_s2=0.0, self_collision=False)) as sim:
        sim.reset_pose(clearance_m=0.2)  # floating, no gravity: free body
        m = sim.total_mass()
        sim.push("torso", [1.8, 0.0, 0.0], 0.1)  # 0.1 s of 1.8 N: impulse 0.18 N s
        sim.step(150)
        c0 = sim.center_of_mass()
        sim.step(100)  # 0.1 s after the push ended
        v = (sim.center_of_mass() - c0) / 0.1  # CoM velocity: momentum = impulse
        assert v[0] == pytest.approx(0.18 / m, rel=0.02)
        assert np.abs(v[1:]).max() < 1e-3
        with pytest.raises(ValueError, match="push force"):
            sim.push("torso", [1.0, float("nan"), 0.0], 0.1)
        with pytest.raises(UnknownLink, match="'tail'"):
            sim.push("tail", [1.0, 0.0, 0.0], 0.1)


def test_outside_view_shows_the_robot():
    with Simulation() as sim:
        sim.reset_pose()
        img = sim.render_view([0.6, 0.0, 0.25], [0.0, 0.0, 0.25], width=160, height=120)
        sim.pb.resetBasePositionAndOrientation(sim.robot, [5, 5, 0.3], [0, 0, 0, 1],
                                               physicsClientId=sim.client)
        empty = sim.render_view([0.6, 0.0, 0.25], [0.0, 0.0, 0.25], width=160, height=120)
        with pytest.raises(ValueError, match="two different"):
            sim.render_view([0, 0, 1], [0, 0, 1])
    assert img.shape == (120, 160, 3)
    # the robot fills the middle of the picture; without it the same pixels show the sky
    diff = np.abs(img[40:80, 70:90].astype(int) - empty[40:80, 70:90]).mean()
    assert diff > 30


def test_ntuhr1_stands_too():
    with Simulation(SimConfig(model="ntuhr1")) as sim:
        assert sim.model.dof == 21 and sim.total_mass() == pytest.approx(1.5, abs=0.01)
        sim.reset_pose(pelvis_drop_m=0.02)
        sim.step(500)
        st = sim.state()
        assert not sim.fallen() and all(st.sole_contact.values())
        assert sum(st.sole_force_n.values()) == pytest.approx(sim.total_mass() * G, rel=0.05)
