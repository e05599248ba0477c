"""The control set U of the RRT and the leg limits it must respect (report, section 1).

The report writes U as {(2.0, 0), (1.4, +pi/6), (1.4, -pi/6)}: arcs of (length, heading
change) in units of one step of the robot, and says U follows from the legs' forward
kinematics. What that derivation was is not in the material we have (docs/report.md), so
here the *limits* are derived from the URDF, with the leg IK of
:class:`ntuhr_description.robot_model.RobotModel`, and U is checked against them:

* :func:`leg_limits`: at the walking crouch, with the soles ``W`` apart and the pelvis
  midway between them, the longest forward and backward step, the widest side step and the
  sharpest turn for which both legs have an IK solution inside their joint limits, and the
  sharpest turn in place for which the soles keep their clearance (the sole rectangles of
  the URDF);
* :func:`control_set`: ``"report"`` is the report's U (one unit = ``NOMINAL_STEP_M``, NTUHR-II's
  nominal step, 0.06 m); ``"robot"`` adds turning in place by +-pi/6, which the legs allow
  (the hip yaw range) and without which a robot facing a wall 10 cm ahead has no move.
  ``"robot"`` is the default of ``ntuhr plan`` and of the planner node alike.

A control longer than one step is walked as several footsteps (the footstep generator cuts
it within its bounds), so U is bounded by the footstep bounds, and those by the legs:
``check_controls`` raises when a footstep bound exceeds what the legs reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ntuhr_common.types import Footstep
from ntuhr_description.feet import WALKER_SOLE_CLEARANCE_M, FootstepLimits, sole_corners, soles_gap

from .footsteps import step_centres
from .rrt import DEFAULT_CONTROLS, NOMINAL_STEP_M, TURN_IN_PLACE

CONTROL_SETS: tuple[str, ...] = ("report", "robot")
#: the walking controller's crouch (ntuhr_description.walking.WalkingConfig.pelvis_drop_m) [m]
WALKING_PELVIS_DROP_M = 0.025


def control_set(name: str) -> tuple[tuple[float, float], ...]:
    """The control set ``"report"`` (the report's U) or ``"robot"`` (U + turning in place)."""
    if name == "report":
        return DEFAULT_CONTROLS
    if name == "robot":
        return DEFAULT_CONTROLS + TURN_IN_PLACE
    raise ValueError(f"control set {name!r} must be one of {', '.join(CONTROL_SETS)}")


@dataclass(frozen=True)
class LegLimits:
    """What one step may do, from the URDF's kinematics (module docstring) [m, rad].

    Displacements are the swing sole's relative to the stance sole, in the stance sole's
    frame; ``max_turn_rad`` the heading change both legs reach (hip yaw, IK);
    ``max_turn_in_place_rad`` the one the soles allow when the feet stay ``W`` apart (each
    sole rotating about its centre keeps ``WALKER_SOLE_CLEARANCE_M``, what the walker checks)."""

    robot: str
    pelvis_drop_m: float
    foot_separation_m: float
    max_forward_m: float
    max_backward_m: float
    max_side_m: float
    max_turn_rad: float
    max_turn_in_place_rad: float


def _reachable(model, dx: float, dy: float, dyaw: float, w: float, height: float) -> bool:
    """Both legs reach: stance (right) sole at (0, -w/2, 0), swing (left) sole at
    (dx, w/2 + dy, dyaw), the pelvis midway at ``height`` above the soles, half-turned."""
    from ntuhr_description.errors import KinematicsError
    from ntuhr_description.robot_model import invert, pose_xyz_rpy

    base = pose_xyz_rpy(dx / 2, dy / 2, height, yaw=dyaw / 2)
    soles = {"right": pose_xyz_rpy(0.0, -w / 2, 0.0), "left": pose_xyz_rpy(dx, w / 2 + dy, 0.0, yaw=dyaw)}
    inv = invert(base)
    try:
        for side, T in soles.items():
            model.leg_ik(side, inv @ T)
    except KinematicsError:
        return False
    return True


def _largest(ok, hi: float, iters: int = 40) -> float:
    """The largest x in [0, hi] with ok(x), for ok true at 0 and monotone."""
    lo = 0.0
    if ok(hi):
        return hi
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


@lru_cache(maxsize=4)
def leg_limits(robot: str = "ntuhr2", pelvis_drop_m: float = WALKING_PELVIS_DROP_M,
               sole_length_m: float | None = None, sole_width_m: float | None = None) -> LegLimits:
    """The step limits of ``robot``'s legs (module docstring), from its URDF."""
    from ntuhr_description.robot_model import load_model

    model = load_model(robot)
    dims = model.dimensions
    w = float(dims.hip_width_m)
    height = float(dims.base_height_m) - pelvis_drop_m
    span = 2.0 * float(dims.leg_length_m)

    def fwd(x: float) -> bool:
        return _reachable(model, x, 0.0, 0.0, w, height)

    def back(x: float) -> bool:
        return _reachable(model, -x, 0.0, 0.0, w, height)

    def side(y: float) -> bool:
        return _reachable(model, 0.0, y, 0.0, w, height)

    def turn(a: float) -> bool:
        return _reachable(model, 0.0, 0.0, a, w, height)

    sl = float(dims.sole_size_m[0]) if sole_length_m is None else sole_length_m
    sw = float(dims.sole_size_m[1]) if sole_width_m is None else sole_width_m

    def in_place(a: float) -> bool:
        stance = Footstep("right", 0.0, -w / 2, 0.0)
        swing = Footstep("left", 0.0, w / 2, a)
        return soles_gap(*sole_corners([stance, swing], sl, sw)) >= WALKER_SOLE_CLEARANCE_M

    return LegLimits(
        robot=robot,
        pelvis_drop_m=pelvis_drop_m,
        foot_separation_m=w,
        max_forward_m=_largest(fwd, span),
        max_backward_m=_largest(back, span),
        max_side_m=_largest(side, span),
        max_turn_rad=_largest(turn, 3.0),
        max_turn_in_place_rad=_largest(in_place, math.pi / 2),
    )


def check_controls(limits: FootstepLimits, legs: LegLimits) -> None:
    """Raise ``ValueError`` if a footstep bound asks more than the legs reach."""
    if limits.step_bound_m > legs.max_forward_m:
        raise ValueError(f"a {limits.step_bound_m} m step exceeds the legs' forward reach {legs.max_forward_m:.3f} m")
    if limits.turn_bound_rad > min(legs.max_turn_rad, legs.max_turn_in_place_rad):
        raise ValueError(
            f"a {limits.turn_bound_rad} rad turn per step exceeds what the legs ({legs.max_turn_rad:.2f} rad) "
            f"or the soles in place ({legs.max_turn_in_place_rad:.2f} rad) allow")


def controls_table() -> list[dict[str, object]]:
    """The rows of docs/report.md's control table: each control of the two sets, in metres
    and radians, with the footsteps each generator cuts it into."""
    rows: list[dict[str, object]] = []
    robot = control_set("robot")
    for length, turn in robot:
        if length == 0:
            end = np.array([0.0, 0.0, turn])
        elif turn == 0:
            end = np.array([length, 0.0, 0.0])
        else:
            r = length / turn
            end = np.array([r * math.sin(turn), r * (1 - math.cos(turn)), turn])
        path = np.vstack([np.zeros(3), end])
        rows.append({
            "length_m": round(length, 4), "turn_rad": round(turn, 4),
            "units": f"({length / NOMINAL_STEP_M:.1f}, {turn / math.pi * 180:+.0f} deg)",
            "in_report": (length, turn) in control_set("report"),
            "footsteps_adapted": int(step_centres(path, FootstepLimits()).shape[0]),
            "footsteps_report": int(step_centres(path, FootstepLimits.report()).shape[0]),
        })
    return rows
