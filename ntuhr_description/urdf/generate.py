#!/usr/bin/env python3
"""Generate ``ntuhr2.urdf`` (NTUHR-II) and ``ntuhr1.urdf`` (NTUHR-I) from one parametric layout.

Run ``python ntuhr_description/urdf/generate.py`` after changing a number here; the
committed URDF files must equal this script's output (a unit test checks it).

What is published (NTUHR report, section 5 and Table 5): NTUHR-II is 450 mm tall, weighs
1.8 kg and has 24 DOF; NTUHR-I is 390 mm, 1.5 kg, 21 DOF. The NTUHR-II design rules are:
thigh (hip-knee) length equal to shank (knee-ankle) length, hip, knee and ankle pitch axes on
one line in the standing pose, a large knee range (the special knee shape), an aluminium-alloy
frame. **No link data is published**: every length, mass, limit and shape below is an
assumption chosen to meet those figures, written down in ``docs/description.md``:

* Legs (both robots): hip yaw -> hip roll -> hip pitch -> knee -> ankle pitch -> ankle roll,
  the three hip axes meet in one point (the hip point), the two ankle axes meet in one point
  (the ankle point), and in the zero pose the hip point, knee axis and ankle point lie on one
  vertical line on NTUHR-II: this is the joint structure of Kajita's analytic leg IK. NTUHR-I's
  knee axis sits ``knee_dx`` ahead of that line (the report's Fig. 22: the alignment is
  NTUHR-II's change), and its leg IK is numeric. The sole centre is directly below the ankle
  point.
* Axes, REP 103: x forward, y left, z up; yaw joints turn about +z, roll about +x, pitch about
  +y, for both sides (so +roll moves the left foot outwards and the right foot inwards; a
  positive knee angle bends the knee, a negative hip pitch swings the leg forward).
* Mass: servos of the ~3 N m class (about 55-65 g each in reality) dominate; the split below
  puts 0.4 kg in each NTUHR-II leg, 0.33 kg in the torso (battery, controller boards), the rest
  in pelvis, arms and head. Each link is a uniform solid box (its inertia follows from its box).
* Frame-only links (base_link, soles, hands, cameras, optical frames) carry a tiny inertial
  (1e-4 kg): PyBullet gives 1 kg to a link without an ``<inertial>``. ``base_link`` is the root
  at the pelvis centre (REP 120) with a fixed joint to ``pelvis``, which carries the pelvis mass.
  KDL (robot_state_publisher) prints one harmless warning about an inertia on the root.
* Collision shapes are boxes, only on the links that can touch the world or each other (pelvis,
  thighs, shanks, feet, torso, upper arms, forearms, head); each shape is kept clear of its
  non-ancestor neighbours in the zero pose so that self-collision can be switched on.
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
TINY_MASS = 1e-4  # [kg] for frame-only links
TINY_INERTIA = 1e-8  # [kg m^2]

# Materials: anodised aluminium frame, dark servo cases, a lighter head shell.
MATERIALS = {
    "aluminium": (0.75, 0.77, 0.80, 1.0),
    "servo": (0.12, 0.12, 0.14, 1.0),
    "shell": (0.90, 0.55, 0.15, 1.0),
    "sole": (0.20, 0.20, 0.22, 1.0),
}

AXES = {"yaw": (0, 0, 1), "roll": (1, 0, 0), "pitch": (0, 1, 0)}


@dataclass(frozen=True)
class RobotSpec:
    """Every number that shapes one robot [m, kg, rad]."""

    name: str
    long_name: str
    # legs
    ankle_height: float  # ankle point -> sole surface
    shank: float  # knee -> ankle point
    thigh: float  # hip point -> knee
    hip_dy: float  # lateral offset of the hip point from the pelvis centre
    hip_dz: float  # pelvis origin -> hip point (downwards)
    hip_yaw_above: float  # hip yaw joint origin above the hip point (on the yaw axis)
    sole: tuple[float, float, float]  # length x width x thickness
    knee_range: tuple[float, float]
    # upper body
    waist: tuple[str, ...]  # waist joint kinds, bottom up
    waist_dz: float  # pelvis origin -> first waist joint
    waist_gap: float  # between consecutive waist joints
    torso_box: tuple[float, float, float]
    shoulder_dz: float  # torso frame -> shoulder axes
    shoulder_dy: float
    arm: tuple[str, ...]  # arm joint names (without side prefix), shoulder outwards
    upper_arm: float
    forearm: float
    neck_dz: float  # torso frame -> neck yaw joint
    neck_gap: float  # neck yaw -> neck pitch joint
    head_box: tuple[float, float, float]
    head_center: tuple[float, float, float]  # box centre in the head frame (neck pitch axis)
    camera_xyz: tuple[float, float, float]  # left camera origin in the head frame
    masses: dict[str, float]  # link role -> mass [kg]
    # knee axis this far ahead (+x) of the hip point at q = 0, the ankle back below the hip:
    # 0 = hip, knee and ankle pitch axes in line (NTUHR-II's design rule, report Fig. 22)
    knee_dx: float = 0.0


# NTUHR-II: 450 mm, 1.8 kg, 24 DOF (6 per leg, 4 per arm, 2 waist, 2 neck).
NTUHR2 = RobotSpec(
    name="ntuhr2",
    long_name="NTUHR-II",
    ankle_height=0.030,
    shank=0.100,
    thigh=0.100,
    hip_dy=0.040,
    hip_dz=0.035,
    hip_yaw_above=0.015,
    sole=(0.10, 0.06, 0.01),
    knee_range=(0.0, 2.6),  # 0..149 deg: the "special knee shape" of section 5
    waist=("yaw", "pitch"),
    waist_dz=0.025,
    waist_gap=0.020,
    torso_box=(0.070, 0.120, 0.075),
    shoulder_dz=0.055,
    shoulder_dy=0.080,
    arm=("shoulder_pitch", "shoulder_roll", "arm_yaw", "elbow"),
    upper_arm=0.070,
    forearm=0.070,
    neck_dz=0.080,
    neck_gap=0.012,
    head_box=(0.055, 0.090, 0.060),
    head_center=(-0.0025, 0.0, 0.018),
    camera_xyz=(0.030, 0.030, 0.030),
    masses={
        "pelvis": 0.20,
        "hip_yaw": 0.03,
        "hip_roll": 0.05,
        "thigh": 0.12,
        "shank": 0.10,
        "ankle": 0.03,
        "foot": 0.07,
        "waist_link": 0.05,
        "torso": 0.33,
        "shoulder": 0.02,
        "upper_arm": 0.045,
        "elbow_link": 0.035,
        "forearm": 0.06,
        "neck": 0.02,
        "head": 0.08,
    },
)

# NTUHR-I: 390 mm, 1.5 kg, 21 DOF (6 per leg, 3 per arm, 1 waist, 2 neck). It predates the
# NTUHR-II design rules: unequal thigh and shank, a smaller knee range, and pitch axes NOT in
# line (report Fig. 22 presents the alignment as NTUHR-II's change): the knee axis sits 12 mm
# ahead of the hip and ankle pitch axes (the offset is an assumption; none is published).
NTUHR1 = RobotSpec(
    name="ntuhr1",
    long_name="NTUHR-I",
    ankle_height=0.030,
    shank=0.080,
    thigh=0.085,
    hip_dy=0.040,
    hip_dz=0.030,
    hip_yaw_above=0.015,
    sole=(0.10, 0.065, 0.01),
    knee_range=(0.0, 2.0),
    knee_dx=0.012,
    waist=("yaw",),
    waist_dz=0.022,
    waist_gap=0.0,
    torso_box=(0.070, 0.120, 0.085),
    shoulder_dz=0.065,
    shoulder_dy=0.080,
    arm=("shoulder_pitch", "shoulder_roll", "elbow"),
    upper_arm=0.060,
    forearm=0.060,
    neck_dz=0.088,
    neck_gap=0.010,
    head_box=(0.055, 0.085, 0.054),
    head_center=(-0.0025, 0.0, 0.018),
    camera_xyz=(0.030, 0.030, 0.018),
    masses={
        "pelvis": 0.18,
        "hip_yaw": 0.025,
        "hip_roll": 0.045,
        "thigh": 0.10,
        "shank": 0.08,
        "ankle": 0.025,
        "foot": 0.065,
        "waist_link": 0.0,  # no waist pitch: the torso sits on the waist yaw joint
        "torso": 0.285,
        "shoulder": 0.02,
        "upper_arm": 0.06,
        "elbow_link": 0.0,  # no arm yaw
        "forearm": 0.055,
        "neck": 0.02,
        "head": 0.065,
    },
)

# Joint limits [rad] for the left side; right-side roll/yaw limits are mirrored.
LIMITS = {
    "hip_yaw": (-0.8, 0.8),
    "hip_roll": (-0.5, 0.7),
    "hip_pitch": (-1.8, 1.0),
    "ankle_pitch": (-1.2, 1.2),
    "ankle_roll": (-0.6, 0.6),
    "waist_yaw": (-1.2, 1.2),
    "waist_pitch": (-0.3, 1.2),
    "shoulder_pitch": (-2.8, 2.8),
    "shoulder_roll": (-0.3, 1.8),
    "arm_yaw": (-1.6, 1.6),
    "elbow": (-2.4, 0.0),
    "neck_yaw": (-1.6, 1.6),
    "neck_pitch": (-0.6, 1.0),
}
EFFORT = 3.0  # [N m] small servo class
VELOCITY = 6.0  # [rad/s]
DAMPING = 0.02  # [N m s/rad]
FRICTION = 0.01  # [N m]


def _fmt(v: float) -> str:
    text = f"{round(v, 12):.10g}"
    return "0" if text == "-0" else text


def _vec(values) -> str:
    return " ".join(_fmt(float(v)) for v in values)


class _Builder:
    def __init__(self, name: str) -> None:
        self.robot = ET.Element("robot", name=name)
        for mat, rgba in MATERIALS.items():
            m = ET.SubElement(self.robot, "material", name=mat)
            ET.SubElement(m, "color", rgba=_vec(rgba))
        self.link_count = 0
        self.masses: dict[str, float] = {}

    def link(
        self,
        name: str,
        mass: float | None,
        box: tuple[float, float, float] | None = None,
        center: tuple[float, float, float] = (0.0, 0.0, 0.0),
        *,
        collision: bool = False,
        collision_box: tuple[float, float, float] | None = None,
        collision_center: tuple[float, float, float] | None = None,
        material: str = "aluminium",
        comment: str | None = None,
    ) -> None:
        if comment:
            self.robot.append(ET.Comment(f" {comment} "))
        el = ET.SubElement(self.robot, "link", name=name)
        inertial = ET.SubElement(el, "inertial")
        if mass is None or box is None:
            m = TINY_MASS
            ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
            ET.SubElement(inertial, "mass", value=_fmt(m))
            ET.SubElement(
                inertial,
                "inertia",
                ixx=_fmt(TINY_INERTIA), ixy="0", ixz="0",
                iyy=_fmt(TINY_INERTIA), iyz="0", izz=_fmt(TINY_INERTIA),
            )
        else:
            m = mass
            a, b, c = box
            ET.SubElement(inertial, "origin", xyz=_vec(center), rpy="0 0 0")
            ET.SubElement(inertial, "mass", value=_fmt(m))
            ET.SubElement(
                inertial,
                "inertia",
                ixx=_fmt(m * (b * b + c * c) / 12), ixy="0", ixz="0",
                iyy=_fmt(m * (a * a + c * c) / 12), iyz="0",
                izz=_fmt(m * (a * a + b * b) / 12),
            )
            vis = ET.SubElement(el, "visual")
            ET.SubElement(vis, "origin", xyz=_vec(center), rpy="0 0 0")
            geom = ET.SubElement(vis, "geometry")
            ET.SubElement(geom, "box", size=_vec(box))
            ET.SubElement(vis, "material", name=material)
        if collision:
            col = ET.SubElement(el, "collision")
            ET.SubElement(
                col, "origin", xyz=_vec(collision_center or center), rpy="0 0 0"
            )
            geom = ET.SubElement(col, "geometry")
            ET.SubElement(geom, "box", size=_vec(collision_box or box))
        self.masses[name] = m
        self.link_count += 1

    def joint(
        self,
        name: str,
        parent: str,
        child: str,
        xyz: tuple[float, float, float],
        *,
        kind: str | None = None,
        limits: tuple[float, float] | None = None,
        rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        jtype = "fixed" if kind is None else "revolute"
        el = ET.SubElement(self.robot, "joint", name=name, type=jtype)
        ET.SubElement(el, "parent", link=parent)
        ET.SubElement(el, "child", link=child)
        ET.SubElement(el, "origin", xyz=_vec(xyz), rpy=_vec(rpy))
        if kind is not None:
            assert limits is not None
            ET.SubElement(el, "axis", xyz=_vec(AXES[kind]))
            ET.SubElement(
                el,
                "limit",
                lower=_fmt(limits[0]),
                upper=_fmt(limits[1]),
                effort=_fmt(EFFORT),
                velocity=_fmt(VELOCITY),
            )
            ET.SubElement(el, "dynamics", damping=_fmt(DAMPING), friction=_fmt(FRICTION))


def _side_limits(joint: str, side: str) -> tuple[float, float]:
    lo, hi = LIMITS[joint]
    if side == "r" and ("roll" in joint or "yaw" in joint):
        return (-hi, -lo)
    return (lo, hi)


def build(spec: RobotSpec) -> tuple[ET.Element, dict[str, float]]:
    """The URDF tree of ``spec`` and a summary (height, mass, DOF) computed from its numbers.

    The links are written in one order (the committed URDFs are compared with this text):
    base and pelvis, the two legs, the waist and torso, the two arms, the neck, head and
    cameras."""
    b = _Builder(spec.name)
    b.robot.append(ET.Comment(
        f" {spec.long_name}: generated by ntuhr_description/urdf/generate.py; do not edit by "
        "hand. All link data are documented assumptions (docs/description.md). "
    ))
    _add_pelvis(b, spec)
    dof = sum(_add_leg(b, spec, s, sign) for s, sign in (("l", 1.0), ("r", -1.0)))
    dof += _add_waist(b, spec)
    dof += sum(_add_arm(b, spec, s, sign) for s, sign in (("l", 1.0), ("r", -1.0)))
    dof += _add_head(b, spec)
    return b.robot, _summary(spec, b, dof)


def _add_pelvis(b: _Builder, spec: RobotSpec) -> None:
    """``base_link`` (the root frame at the pelvis centre) and the pelvis plate."""
    b.link("base_link", None, comment="root frame at the pelvis centre (REP 120); tiny inertial")
    pelvis_box = (0.070, 2 * spec.hip_dy + 0.030, 0.040)
    pelvis_center = (0.0, 0.0, -spec.hip_dz + spec.hip_yaw_above + 0.020)
    b.link("pelvis", spec.masses["pelvis"], pelvis_box, pelvis_center, collision=True,
           comment="pelvis: hip yaw servos and the pelvis plate")
    b.joint("base_link_to_pelvis", "base_link", "pelvis", (0, 0, 0))


def _add_leg(b: _Builder, spec: RobotSpec, s: str, sign: float) -> int:
    """One leg (``s`` "l" or "r", ``sign`` +1 / -1 for its side): hip yaw, roll, pitch, knee,
    ankle pitch, roll, then the sole frame; returns its 6 DOF."""
    m = spec.masses
    seg_w = (0.035, 0.030)  # thigh/shank box x, y
    b.link(f"{s}_hip_yaw_link", m["hip_yaw"], (0.030, 0.030, spec.hip_yaw_above),
           (0, 0, -spec.hip_yaw_above / 2), material="servo",
           comment=f"{'left' if s == 'l' else 'right'} leg")
    b.joint(f"{s}_hip_yaw", "pelvis", f"{s}_hip_yaw_link",
            (0, sign * spec.hip_dy, -spec.hip_dz + spec.hip_yaw_above),
            kind="yaw", limits=_side_limits("hip_yaw", s))
    b.link(f"{s}_hip_roll_link", m["hip_roll"], (0.040, 0.030, 0.030), (0, 0, 0),
           material="servo")
    b.joint(f"{s}_hip_roll", f"{s}_hip_yaw_link", f"{s}_hip_roll_link",
            (0, 0, -spec.hip_yaw_above), kind="roll", limits=_side_limits("hip_roll", s))
    # thigh and shank collision boxes stop 15 mm short of each joint so neighbours
    # (thigh/shank of the other leg, the arms) never start in contact.
    L = spec.thigh
    kx = spec.knee_dx
    b.link(f"{s}_thigh_link", m["thigh"], (*seg_w, L), (kx / 2, 0, -L / 2), collision=True,
           collision_box=(*seg_w, L - 0.030))
    b.joint(f"{s}_hip_pitch", f"{s}_hip_roll_link", f"{s}_thigh_link", (0, 0, 0),
            kind="pitch", limits=_side_limits("hip_pitch", s))
    L2 = spec.shank
    b.link(f"{s}_shank_link", m["shank"], (*seg_w, L2), (-kx / 2, 0, -L2 / 2), collision=True,
           collision_box=(*seg_w, L2 - 0.030))
    b.joint(f"{s}_knee", f"{s}_thigh_link", f"{s}_shank_link", (kx, 0, -spec.thigh),
            kind="pitch", limits=spec.knee_range)
    b.link(f"{s}_ankle_link", m["ankle"], (0.030, 0.030, 0.030), (0, 0, 0),
           material="servo")
    b.joint(f"{s}_ankle_pitch", f"{s}_shank_link", f"{s}_ankle_link", (-kx, 0, -spec.shank),
            kind="pitch", limits=_side_limits("ankle_pitch", s))
    sl, sw, st = spec.sole
    h = spec.ankle_height
    # foot: the sole plate is the collision shape; the inertia is that of a box from
    # the sole up to the ankle (bracket + plate).
    b.link(f"{s}_foot_link", m["foot"], (sl, sw, h), (0, 0, -h / 2), collision=True,
           collision_box=(sl, sw, st), collision_center=(0, 0, -h + st / 2),
           material="sole")
    b.joint(f"{s}_ankle_roll", f"{s}_ankle_link", f"{s}_foot_link", (0, 0, 0),
            kind="roll", limits=_side_limits("ankle_roll", s))
    b.link(f"{s}_sole", None, comment="sole frame: centre of the sole's contact surface")
    b.joint(f"{s}_sole_joint", f"{s}_foot_link", f"{s}_sole", (0, 0, -h))
    return 6


def _add_waist(b: _Builder, spec: RobotSpec) -> int:
    """The waist joints bottom up, the last one carrying the torso; returns their DOF."""
    m = spec.masses
    parent = "pelvis"
    z = spec.waist_dz
    for i, kind in enumerate(spec.waist):
        last = i == len(spec.waist) - 1
        child = "torso" if last else "waist_link"
        if not last:
            b.link("waist_link", m["waist_link"], (0.040, 0.060, spec.waist_gap),
                   (0, 0, spec.waist_gap / 2), material="servo", comment="waist")
        else:
            tb = spec.torso_box
            b.link("torso", m["torso"], tb, (0, 0, tb[2] / 2), collision=True,
                   comment="torso: battery, controller, servo bus boards")
        b.joint(f"waist_{kind}", parent, child, (0, 0, z), kind=kind,
                limits=LIMITS[f"waist_{kind}"])
        parent = child
        z = spec.waist_gap
    return len(spec.waist)


def _add_arm(b: _Builder, spec: RobotSpec, s: str, sign: float) -> int:
    """One arm, shoulder outwards (``spec.arm``), then the hand frame; returns its DOF."""
    m = spec.masses
    arm_w = 0.030
    prev = "torso"
    xyz: tuple[float, float, float] = (0.0, sign * spec.shoulder_dy, spec.shoulder_dz)
    has_yaw = "arm_yaw" in spec.arm
    for jname in spec.arm:
        if jname == "shoulder_pitch":
            child = f"{s}_shoulder_link"
            b.link(child, m["shoulder"], (0.030, 0.020, 0.030), (0, 0, 0), material="servo",
                   comment=f"{'left' if s == 'l' else 'right'} arm")
            kind, nxt = "pitch", (0.0, 0.0, 0.0)
        elif jname == "shoulder_roll":
            child = f"{s}_upper_arm_link"
            seg = spec.upper_arm / 2 if has_yaw else spec.upper_arm
            b.link(child, m["upper_arm"], (arm_w, arm_w, seg), (0, 0, -seg / 2),
                   collision=True, collision_box=(arm_w, arm_w, seg - 0.020),
                   collision_center=(0, 0, -seg / 2 - 0.005))
            kind, nxt = "roll", (0.0, 0.0, -seg)
        elif jname == "arm_yaw":
            child = f"{s}_elbow_link"
            seg = spec.upper_arm / 2
            b.link(child, m["elbow_link"], (arm_w, arm_w, seg), (0, 0, -seg / 2),
                   material="servo")
            kind, nxt = "yaw", (0.0, 0.0, -seg)
        else:  # elbow
            child = f"{s}_forearm_link"
            f = spec.forearm
            b.link(child, m["forearm"], (0.025, 0.025, f), (0, 0, -f / 2), collision=True,
                   collision_box=(0.025, 0.025, f - 0.015),
                   collision_center=(0, 0, -f / 2 - 0.0075))
            kind, nxt = "pitch", (0.0, 0.0, -f)
        b.joint(f"{s}_{jname}", prev, child, xyz, kind=kind, limits=_side_limits(jname, s))
        prev, xyz = child, nxt
    b.link(f"{s}_hand", None, comment="hand frame at the forearm tip")
    b.joint(f"{s}_hand_joint", prev, f"{s}_hand", xyz)
    return len(spec.arm)


def _add_head(b: _Builder, spec: RobotSpec) -> int:
    """Neck yaw and pitch, the head, and the two cameras with their optical frames; returns 2."""
    m = spec.masses
    b.link("neck_link", m["neck"], (0.030, 0.030, spec.neck_gap), (0, 0, spec.neck_gap / 2),
           material="servo", comment="neck and head")
    b.joint("neck_yaw", "torso", "neck_link", (0, 0, spec.neck_dz), kind="yaw",
            limits=LIMITS["neck_yaw"])
    b.link("head", m["head"], spec.head_box, spec.head_center, collision=True, material="shell")
    b.joint("neck_pitch", "neck_link", "head", (0, 0, spec.neck_gap), kind="pitch",
            limits=LIMITS["neck_pitch"])
    cx, cy, cz = spec.camera_xyz
    for cam, sign in (("left", 1.0), ("right", -1.0)):
        b.link(f"{cam}_camera_link", None,
               comment=f"{cam} camera (x forward); origin off every joint origin")
        b.joint(f"{cam}_camera_joint", "head", f"{cam}_camera_link", (cx, sign * cy, cz))
        b.link(f"{cam}_camera_optical_frame", None, comment="REP 103 optical: z fwd, x right, y down")
        b.joint(f"{cam}_camera_optical_joint", f"{cam}_camera_link",
                f"{cam}_camera_optical_frame", (0, 0, 0), rpy=(-math.pi / 2, 0.0, -math.pi / 2))
    return 2


def _summary(spec: RobotSpec, b: _Builder, dof: int) -> dict[str, float]:
    """Height of the zero pose (sole surface to the head top), mass, DOF and base height, from
    the numbers."""
    z_base = spec.ankle_height + spec.shank + spec.thigh + spec.hip_dz
    z_neck = z_base + spec.waist_dz + spec.waist_gap * (len(spec.waist) - 1) + spec.neck_dz
    z_top = z_neck + spec.neck_gap + spec.head_center[2] + spec.head_box[2] / 2
    return {"height_m": z_top, "mass_kg": sum(b.masses.values()), "dof": dof,
            "base_height_m": z_base}


def render(spec: RobotSpec) -> str:
    """The URDF text of ``spec``."""
    tree, _ = build(spec)
    ET.indent(tree, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(tree, encoding="unicode") + "\n"


def main(argv: list[str] | None = None) -> int:
    out = Path(argv[0]) if argv else HERE
    for spec in (NTUHR2, NTUHR1):
        _, summary = build(spec)
        (out / f"{spec.name}.urdf").write_text(render(spec))
        print(f"{spec.name}: " + ", ".join(f"{k}={v:.4g}" for k, v in summary.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
