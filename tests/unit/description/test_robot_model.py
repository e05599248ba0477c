"""The NTUHR-II / NTUHR-I URDF files and the model read from them (ntuhr_description.robot_model).

The published figures (NTUHR report, Table 5) are checked twice: through our own parser and
through PyBullet's, so a URDF detail one of them reads differently cannot hide.
"""

from __future__ import annotations

import ast
import importlib.util
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ntuhr_description.errors import URDFError
from ntuhr_description.robot_model import (
    RobotModel,
    load_model,
    ntuhr1,
    ntuhr2,
    pose_xyz_rpy,
    urdf_path,
)

pytestmark = pytest.mark.unit

PKG = Path(__file__).resolve().parents[3] / "ntuhr_description"
TABLE5 = {  # name: (DOF, height [m], mass [kg])
    "ntuhr2": (24, 0.45, 1.8),
    "ntuhr1": (21, 0.39, 1.5),
}


@pytest.fixture(scope="module")
def bullet():
    """A DIRECT PyBullet client with both robots loaded at their zero pose (never stepped)."""
    import pybullet as p
    cid = p.connect(p.DIRECT)
    bodies = {}
    for name in TABLE5:
        m = load_model(name)
        bodies[name] = p.loadURDF(
            str(m.path), [0, 0, m.dimensions.base_height_m], useFixedBase=False,
            flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid,
        )
    yield p, cid, bodies
    p.disconnect(cid)


def _bullet_links(p, cid, body):
    """{link name: index} with -1 for the base."""
    out = {p.getBodyInfo(body, physicsClientId=cid)[0].decode(): -1}
    for i in range(p.getNumJoints(body, physicsClientId=cid)):
        out[p.getJointInfo(body, i, physicsClientId=cid)[12].decode()] = i
    return out


# ---- Table 5 through PyBullet --------------------------------------------------------------
@pytest.mark.parametrize("name", list(TABLE5))
def test_table5_figures_through_pybullet(bullet, name):
    p, cid, bodies = bullet
    body = bodies[name]
    dof, height, mass = TABLE5[name]
    n = p.getNumJoints(body, physicsClientId=cid)
    movable = [i for i in range(n) if p.getJointInfo(body, i, physicsClientId=cid)[2] != p.JOINT_FIXED]
    assert len(movable) == dof
    total = sum(p.getDynamicsInfo(body, i, physicsClientId=cid)[0] for i in range(-1, n))
    assert total == pytest.approx(mass, abs=0.05)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for i in range(-1, n):
        a, b = p.getAABB(body, i, physicsClientId=cid)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    # collision shapes: soles at the floor, the head top at the robot's height
    assert lo[2] == pytest.approx(0.0, abs=0.01)
    assert hi[2] - lo[2] == pytest.approx(height, abs=0.01)


@pytest.mark.parametrize("name", list(TABLE5))
def test_every_link_has_an_inertial(bullet, name):
    """No link may fall back to PyBullet's 1 kg default (frames carry 1e-4 kg)."""
    p, cid, bodies = bullet
    body = bodies[name]
    masses = [p.getDynamicsInfo(body, i, physicsClientId=cid)[0]
              for i in range(-1, p.getNumJoints(body, physicsClientId=cid))]
    assert max(masses) < 0.5
    assert min(masses) > 0
    tree = ET.parse(load_model(name).path)
    assert all(link.find("inertial") is not None for link in tree.findall("link"))


@pytest.mark.parametrize("name", list(TABLE5))
def test_joint_limits_through_pybullet(bullet, name):
    p, cid, bodies = bullet
    body = bodies[name]
    m = load_model(name)
    for i in range(p.getNumJoints(body, physicsClientId=cid)):
        info = p.getJointInfo(body, i, physicsClientId=cid)
        if info[2] == p.JOINT_FIXED:
            continue
        j = m.joints[info[1].decode()]
        assert info[8] < info[9]
        assert (info[8], info[9]) == pytest.approx((j.lower, j.upper))
        assert info[10] == pytest.approx(3.0) and info[11] == pytest.approx(6.0)


def test_ntuhr2_design_rules_through_pybullet(bullet):
    """Thigh = shank, and hip / knee / ankle pitch axes on one vertical line (zero pose)."""
    p, cid, bodies = bullet
    body = bodies["ntuhr2"]
    links = _bullet_links(p, cid, body)
    for s in ("l", "r"):
        # a joint's frame is its child link frame (link frame = joint frame in these URDFs)
        pts = [np.array(p.getLinkState(body, links[f"{s}_{ln}"], computeForwardKinematics=True,
                                       physicsClientId=cid)[4])
               for ln in ("thigh_link", "shank_link", "ankle_link")]
        axes = [np.array(p.getJointInfo(body, links[f"{s}_{ln}"], physicsClientId=cid)[13])
                for ln in ("thigh_link", "shank_link", "ankle_link")]
        for a in axes:
            assert np.allclose(a, [0, 1, 0])
        xs = [q[0] for q in pts]
        assert max(xs) - min(xs) < 1e-6  # one line through the three pitch axes
        thigh = pts[0][2] - pts[1][2]
        shank = pts[1][2] - pts[2][2]
        assert thigh == pytest.approx(shank, abs=1e-6)
        assert thigh == pytest.approx(0.10, abs=1e-6)
    d = ntuhr2().dimensions
    assert d.pitch_axes_aligned and d.thigh_m == d.shank_m
    assert d.knee_range_rad[1] - d.knee_range_rad[0] >= 2.5  # large knee range


@pytest.mark.parametrize("name", list(TABLE5))
def test_fk_and_com_match_pybullet(bullet, name):
    p, cid, bodies = bullet
    body = bodies[name]
    m = load_model(name)
    links = _bullet_links(p, cid, body)
    rng = np.random.default_rng(11)
    for _ in range(3):
        q = m.clamp(rng.uniform(-0.6, 0.6, m.dof))
        base = pose_xyz_rpy(*rng.uniform(-0.5, 0.5, 3), *rng.uniform(-0.3, 0.3, 3))
        quat = Rotation.from_matrix(base[:3, :3]).as_quat().tolist()  # x, y, z, w
        p.resetBasePositionAndOrientation(body, base[:3, 3].tolist(), quat, physicsClientId=cid)
        for i in links.values():
            if i >= 0:
                info = p.getJointInfo(body, i, physicsClientId=cid)
                if info[2] != p.JOINT_FIXED:
                    p.resetJointState(body, i, q[m.index[info[1].decode()]], physicsClientId=cid)
        F = m.forward_kinematics(q, base)
        com_pb = np.zeros(3)
        total = 0.0
        for ln, i in links.items():
            if i < 0:
                # the base's reported pose is its inertial frame: undo the inertial offset
                pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
                R = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
                offset = np.array(p.getDynamicsInfo(body, -1, physicsClientId=cid)[3])
                com_pos, link_pos, link_orn = np.array(pos), np.array(pos) - R @ offset, orn
            else:
                st = p.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=cid)
                com_pos, link_pos, link_orn = np.array(st[0]), np.array(st[4]), st[5]
            R = np.array(p.getMatrixFromQuaternion(link_orn)).reshape(3, 3)
            assert np.allclose(link_pos, F[ln][:3, 3], atol=1e-6), ln
            assert np.allclose(R, F[ln][:3, :3], atol=1e-6), ln
            mass = p.getDynamicsInfo(body, i, physicsClientId=cid)[0]
            com_pb += mass * com_pos
            total += mass
        assert total == pytest.approx(m.total_mass, rel=1e-9)
        assert np.allclose(com_pb / total, m.center_of_mass(q, base), atol=1e-6)
    p.resetBasePositionAndOrientation(body, [0, 0, m.dimensions.base_height_m], [0, 0, 0, 1],
                                      physicsClientId=cid)
    for i in range(p.getNumJoints(body, physicsClientId=cid)):
        p.resetJointState(body, i, 0.0, physicsClientId=cid)


# ---- the model's own reading -------------------------------------------------------------
def test_ntuhr2_dimensions():
    d = ntuhr2().dimensions
    assert (d.dof, d.height_m, d.mass_kg) == (24, pytest.approx(0.45, abs=1e-6),
                                              pytest.approx(1.8, abs=0.005))
    assert d.dof_per_part == {"legs": 12, "arms": 8, "waist": 2, "neck": 2}
    assert d.sole_size_m == (0.10, 0.06, 0.01)
    assert d.hip_width_m == pytest.approx(0.08)
    assert d.ankle_height_m == pytest.approx(0.03)
    assert d.camera_baseline_m == pytest.approx(0.06)
    assert d.max_effort_nm == pytest.approx(3.0) and d.max_velocity_rad_s == pytest.approx(6.0)
    assert sum(d.masses_by_part.values()) == pytest.approx(d.mass_kg)


def test_ntuhr1_dimensions():
    d = ntuhr1().dimensions
    assert (d.dof, d.height_m) == (21, pytest.approx(0.39, abs=1e-6))
    assert d.mass_kg == pytest.approx(1.5, abs=0.005)
    assert sum(d.dof_per_part.values()) == 21


def test_joint_table_is_consistent():
    m = ntuhr2()
    assert len(m.joint_names) == m.dof == len(set(m.joint_names))
    assert np.all(m.lower < m.upper)
    assert m.root == "base_link"
    for frame in ("base_link", "torso", "head", "l_sole", "r_sole", "left_camera_link",
                  "left_camera_optical_frame", "right_camera_link", "right_camera_optical_frame"):
        assert frame in m.links
    # camera origins sit off every joint origin (TinyRenderer can freeze on a joint origin)
    F = m.forward_kinematics()
    cams = [F[c][:3, 3] for c in ("left_camera_link", "right_camera_link")]
    for j in m.joints.values():
        if j.movable:
            for c in cams:
                assert np.linalg.norm(F[j.child][:3, 3] - c) > 0.01


def test_committed_urdf_matches_generator():
    spec = importlib.util.spec_from_file_location("ntuhr_urdf_generate", PKG / "urdf" / "generate.py")
    gen = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = gen  # dataclasses look their module up while the class is built
    try:
        spec.loader.exec_module(gen)
    finally:
        del sys.modules[spec.name]
    for robot in (gen.NTUHR2, gen.NTUHR1):
        committed = (PKG / "urdf" / f"{robot.name}.urdf").read_text()
        assert committed == gen.render(robot), f"run urdf/generate.py: {robot.name}.urdf is stale"


def test_urdf_path_and_loader_errors(tmp_path):
    assert urdf_path("ntuhr2").name == "ntuhr2.urdf" and urdf_path("ntuhr2").is_file()
    with pytest.raises(URDFError, match="no URDF named 'ntuhr9'"):
        urdf_path("ntuhr9")
    with pytest.raises(URDFError, match="not valid XML"):
        RobotModel("<robot")
    with pytest.raises(URDFError, match="exactly one root link"):
        RobotModel('<robot name="x"><link name="a"/><link name="b"/></robot>')
    with pytest.raises(URDFError, match="unknown link 'c'"):
        RobotModel('<robot name="x"><link name="a"/><joint name="j" type="fixed">'
                   '<parent link="a"/><child link="c"/></joint></robot>')
    with pytest.raises(URDFError, match="needs <limit>"):
        RobotModel('<robot name="x"><link name="a"><inertial><mass value="1"/></inertial></link>'
                   '<link name="b"/><joint name="j" type="revolute"><parent link="a"/>'
                   '<child link="b"/></joint></robot>')
    # a leg that is not in Kajita's form is refused with the reason (a knee out of the hip's
    # sagittal plane; one fore or aft of the hip, NTUHR-I's, is solved numerically)
    text = ntuhr2().urdf_text.replace('<origin xyz="0 0 -0.1" rpy="0 0 0" />',
                                      '<origin xyz="0 0.01 -0.1" rpy="0 0 0" />', 1)
    odd = RobotModel(text)  # still loads: FK, CoM and the facts work
    assert odd.dof == 24 and odd.dimensions.mass_kg == pytest.approx(ntuhr2().total_mass)
    with pytest.raises(URDFError, match="left leg is not in Kajita's form"):
        odd.leg_ik("left", np.eye(4))
    assert odd.leg("right").thigh == pytest.approx(0.1)
    fore = RobotModel(ntuhr2().urdf_text.replace('<origin xyz="0 0 -0.1" rpy="0 0 0" />',
                                                 '<origin xyz="0.01 0 -0.1" rpy="0 0 0" />', 1))
    assert not fore.leg("left").closed_form and fore.leg("right").closed_form
    T = fore.sole_poses(fore.standing_posture(0.02))["left"]
    assert np.allclose(fore.leg_fk("left", fore.leg_ik("left", T)), T, atol=1e-9)


def test_core_imports_no_middleware_or_pybullet():
    """robot_model.py is a pure core: no rclpy, no message packages, no pybullet."""
    for mod in ("robot_model.py", "errors.py"):
        tree = ast.parse((PKG / mod).read_text())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
        assert not any(n.startswith(("rclpy", "pybullet")) or n.endswith("_msgs") for n in names)


# ---- ntuhr describe ------------------------------------------------------------------------
def test_describe_reproduces_table5(capsys):
    from ntuhr_bringup.cli import main

    assert main(["describe", "--json"]) == 0
    models = {m["name"]: m for m in json.loads(capsys.readouterr().out)["models"]}
    for name, (dof, height, mass) in TABLE5.items():
        assert models[name]["dof"] == dof
        assert models[name]["height_m"] == pytest.approx(height, abs=0.005)
        assert models[name]["mass_kg"] == pytest.approx(mass, abs=0.005)
    assert models["ntuhr2"]["dof_per_part"] == {"legs": 12, "arms": 8, "waist": 2, "neck": 2}
    assert main(["describe"]) == 0
    text = capsys.readouterr().out
    assert "NTUHR-I " in text and "NTUHR-II" in text and "450 mm" in text and "1.80 kg" in text


def test_describe_urdf_prints_the_installed_path_last(capsys):
    from ntuhr_bringup.cli import main

    assert main(["describe", "--urdf", "ntuhr2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert Path(lines[-1]) == urdf_path("ntuhr2") and Path(lines[-1]).is_file()
    assert any(line.startswith("l_knee") for line in lines)
    assert main(["describe", "--urdf", "ntuhr9"]) == 2
    assert "no URDF named 'ntuhr9'" in capsys.readouterr().err


def test_the_two_robots_differ_in_the_pitch_axes_as_the_report_says():
    """Report Fig. 22: NTUHR-II puts the hip, knee and ankle pitch axes on one line; NTUHR-I
    did not (its knee 12 mm ahead, an assumption: no offset is published)."""
    one, two = ntuhr1(), ntuhr2()
    assert two.dimensions.pitch_axes_aligned and two.dimensions.pitch_axis_offset_m == 0.0
    assert not one.dimensions.pitch_axes_aligned
    assert one.dimensions.pitch_axis_offset_m == pytest.approx(0.012)
    sides = ("left", "right")
    assert all(two.leg(s).closed_form for s in sides) and not any(one.leg(s).closed_form for s in sides)
    for model, straight in ((two, True), (one, False)):
        leg = model.leg("left")
        F = model.forward_kinematics()
        ankle = F[model.chain(leg.sole_link)[-2].child][:3, 3]  # the ankle point at q = 0
        reach = float(np.linalg.norm(leg.hip - ankle))
        # in line: the zero pose is the straight leg; offset: the knee is bent at q = 0 already
        assert (reach == pytest.approx(leg.thigh + leg.shank, abs=1e-9)) is straight
        # crouching with flat soles: hip and ankle pitch share the knee bend equally only in line
        q = model.standing_posture(0.025)
        names = model.leg_joint_names("left")
        hip_pitch, knee, ankle_pitch = (q[n] for n in names[2:5])
        assert knee > 0 and hip_pitch + knee + ankle_pitch == pytest.approx(0.0, abs=1e-9)  # sole flat
        assert (abs(hip_pitch - ankle_pitch) < 1e-9) is (straight and leg.thigh == leg.shank)
        T = model.sole_poses(q)["left"]
        assert np.allclose(model.leg_fk("left", model.leg_ik("left", T)), T, atol=1e-9)


def test_describe_shows_the_pitch_axes_and_the_ik(capsys):
    from ntuhr_bringup.cli import main

    assert main(["describe"]) == 0
    rows = {line[:20].strip(): line[20:].split() for line in capsys.readouterr().out.splitlines()}
    assert rows["pitch axes in line"] == ["no", "(12", "mm", "apart)", "yes"]
    assert rows["leg IK"] == ["numeric", "closed", "form"]
