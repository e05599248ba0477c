"""What a footstep may be: the one description the planner places steps by and the walker
checks them against.

* :class:`FootstepLimits`: the footstep generator's step bounds (report, section 2), the
  legs' reach in the stance sole's frame, and the sole rectangle;
* :data:`SOLE_LENGTH_M`, :data:`SOLE_WIDTH_M`: NTUHR-II's sole, read from its URDF (the
  ``<robot>_sole`` collision boxes ``urdf/generate.py`` writes from ``RobotSpec.sole``);
* :func:`sole_corners`, :func:`soles_gap`: the sole rectangles and their distance;
* the two clearances the soles keep from each other, side by side:

  - :data:`WALKER_SOLE_CLEARANCE_M` (2 mm): the walking controller refuses a step whose soles
    come closer at landing or anywhere along the swing (``gait.check_footsteps``); the
    planner's turn in place is bounded by it too (``ntuhr_planning.controls``), because it is
    what the walker will check;
  - :data:`PLANNER_SOLE_CLEARANCE_M` (4 mm): the footstep generator widens a landing sole
    (2 mm at a time) until it is this far from the stance sole. It looks at the corner gap at
    landing only; the walker also checks the whole swing and the sideways distance of the sole
    centres (a foot that moves towards the stance foot must land ``min_width_m`` beside it).
    With the generator at 2 mm as well, a tight turn of ``tests/unit/test_plans_are_walkable.py``
    lands 60 mm beside the stance foot after moving 17 mm towards it, and the walker refuses
    the plan; the 2 mm more keep every plan of that test walkable.

Pure: numpy and the URDF; no middleware, no simulator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ntuhr_common.types import Footstep
from ntuhr_description.robot_model import load_model

SOLE_LENGTH_M, SOLE_WIDTH_M = (float(v) for v in load_model("ntuhr2").dimensions.sole_size_m[:2])

#: gap the walking controller asks of the soles, at landing and along the swing [m]
WALKER_SOLE_CLEARANCE_M = 0.002
#: gap the footstep generator leaves at landing: the walker's and a margin for its other checks [m]
PLANNER_SOLE_CLEARANCE_M = 0.004


@dataclass(frozen=True)
class FootstepLimits:
    """What one footstep may be [m, rad]; validated on construction.

    The footstep generator (``ntuhr_planning.footsteps``) places steps by:

    step_max1_m, step_max2_m : L_max1, L_max2 (which one bounds a step depends on ``mode``).
    turn_max1_rad, turn_max2_rad : theta_max1, theta_max2.
    foot_separation_m : W, between the two sole centres of a stance.
    first_side : the foot that steps first (``"auto"``: the inside of the first turn).
    mode : ``"adapted"`` (equal pieces per segment, L_max2 / theta_max2 the upper bounds) or
        ``"report"`` (the report's reference / compared point scan, L_max1 / theta_max1 the
        upper bounds); :meth:`report` gives the latter with NTUHR-II's numbers.

    The walking controller (``gait.check_footsteps``) checks a step by, in the stance sole's
    frame (the swing sole at (dx, dy, dyaw), dy towards the swing side):

    max_forward_m / max_backward_m : reach along the stance foot's x.
    min_width_m / max_width_m : lateral distance of the sole centres.
    max_turn_rad : |dyaw| between the swing target and the stance sole.

    Both use the sole rectangle ``sole_length_m`` x ``sole_width_m`` (the URDF's by default).
    """

    step_max1_m: float = 0.06
    step_max2_m: float = 0.08
    turn_max1_rad: float = 0.2
    turn_max2_rad: float = 0.35
    foot_separation_m: float = 0.08
    first_side: Literal["left", "right", "auto"] = "auto"
    mode: Literal["adapted", "report"] = "adapted"
    max_forward_m: float = 0.12
    max_backward_m: float = 0.08
    min_width_m: float = 0.06
    max_width_m: float = 0.16
    max_turn_rad: float = 0.35
    sole_length_m: float = SOLE_LENGTH_M
    sole_width_m: float = SOLE_WIDTH_M

    @classmethod
    def report(cls, **overrides: object) -> FootstepLimits:
        """The report's generator with NTUHR-II's numbers in the report's roles: L_max1 = 0.08 m
        and theta_max1 = 0.35 rad the most one step may do, L_max2 = 0.06 m and theta_max2 =
        0.2 rad the merge lengths (the same four numbers as the default, each bound where step 1
        puts it)."""
        values: dict[str, object] = {"step_max1_m": 0.08, "step_max2_m": 0.06, "turn_max1_rad": 0.35,
                                     "turn_max2_rad": 0.2, "mode": "report"}
        values.update(overrides)
        return cls(**values)  # type: ignore[arg-type]

    @property
    def step_bound_m(self) -> float:
        """The longest step centre displacement the generator places [m] (before widening)."""
        return self.step_max1_m if self.mode == "report" else self.step_max2_m

    @property
    def turn_bound_rad(self) -> float:
        """The largest heading change of one step the generator places [rad]."""
        return self.turn_max1_rad if self.mode == "report" else self.turn_max2_rad

    def __post_init__(self) -> None:
        if self.mode not in ("adapted", "report"):
            raise ValueError(f"footstep mode {self.mode!r} must be 'adapted' or 'report'")
        for name in ("step_max1_m", "step_max2_m", "turn_max1_rad", "turn_max2_rad", "foot_separation_m",
                     "max_forward_m", "max_backward_m", "max_width_m", "max_turn_rad",
                     "sole_length_m", "sole_width_m"):
            v = getattr(self, name)
            if not (_is_number(v) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} {v!r} must be a positive number")
        if not (_is_number(self.min_width_m) and math.isfinite(self.min_width_m) and self.min_width_m >= 0):
            raise ValueError(f"min_width_m {self.min_width_m!r} must be a number >= 0")
        if self.mode == "report":
            if not self.step_max2_m <= self.step_max1_m:
                raise ValueError(f"report mode: L_max1 is the upper bound (step 1), need L_max2 <= L_max1, "
                                 f"got {self.step_max2_m} > {self.step_max1_m} m")
            if not self.turn_max2_rad <= self.turn_max1_rad:
                raise ValueError(f"report mode: theta_max1 is the upper bound (step 1), need theta_max2 <= "
                                 f"theta_max1, got {self.turn_max2_rad} > {self.turn_max1_rad} rad")
        else:
            if not self.step_max1_m < self.step_max2_m:
                raise ValueError(f"need L_max1 < L_max2, got {self.step_max1_m} >= {self.step_max2_m} m")
            if not self.turn_max1_rad < self.turn_max2_rad:
                raise ValueError(f"need theta_max1 < theta_max2, got {self.turn_max1_rad} >= {self.turn_max2_rad} rad")
        if self.turn_bound_rad >= math.pi:
            which = "theta_max1" if self.mode == "report" else "theta_max2"
            raise ValueError(f"{which} {self.turn_bound_rad} rad must be below pi")
        if self.foot_separation_m < self.sole_width_m:
            raise ValueError(
                f"foot separation {self.foot_separation_m} m is less than the sole width "
                f"{self.sole_width_m} m: the soles would overlap"
            )
        if self.first_side not in ("left", "right", "auto"):
            raise ValueError(f"first_side {self.first_side!r} must be 'left', 'right' or 'auto'")
        if self.min_width_m >= self.max_width_m:
            raise ValueError(f"min_width_m {self.min_width_m} must be below max_width_m {self.max_width_m}")
        if self.max_turn_rad > math.pi / 2:
            raise ValueError(f"max_turn_rad {self.max_turn_rad} must not exceed pi/2")


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float, np.floating, np.integer))


def sole_corners(poses: Sequence[Footstep] | Sequence[Sequence[float]] | np.ndarray,
                 length_m: float = SOLE_LENGTH_M, width_m: float = SOLE_WIDTH_M) -> np.ndarray:
    """(M, 4, 2) corners [m] of the sole rectangles at ``poses``: Footsteps or (x, y, yaw) rows.

    Corners run toe-left, heel-left, heel-right, toe-right (counter-clockwise)."""
    hl, hw = length_m / 2, width_m / 2
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    out = np.empty((len(poses), 4, 2))
    for i, p in enumerate(poses):
        x, y, yaw = (p.x, p.y, p.yaw) if isinstance(p, Footstep) else (p[0], p[1], p[2])
        c, sn = math.cos(yaw), math.sin(yaw)
        out[i] = np.array([x, y]) + local @ np.array([[c, sn], [-sn, c]])
    return out


def soles_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Distance [m] between two convex sole rectangles ((4, 2) corners, as :func:`sole_corners`).

    Apart: the exact distance (the nearest corner-to-edge distance). Touching or overlapping:
    minus the smallest penetration along the rectangles' edge normals (<= 0).

    In plain floats: a long plan asks this once per footstep (more in turns), and the walker
    once per swing sample; numpy's per-call overhead on (4, 2) arrays cost seconds there."""
    pa, pb = [tuple(map(float, p)) for p in a], [tuple(map(float, p)) for p in b]
    deepest = -math.inf  # the separating-axis test's largest separation (< 0: penetration)
    for poly in (pa, pb):
        for i in range(4):
            (x0, y0), (x1, y1) = poly[i], poly[(i + 1) % 4]
            nx, ny = y0 - y1, x1 - x0
            ka = [x * nx + y * ny for x, y in pa]
            kb = [x * nx + y * ny for x, y in pb]
            if max(ka) < min(kb) or max(kb) < min(ka):
                return _corner_edge_distance(pa, pb)
            norm = math.hypot(nx, ny)
            deepest = max(deepest, (min(kb) - max(ka)) / norm, (min(ka) - max(kb)) / norm)
    return min(deepest, 0.0)


def _corner_edge_distance(pa: list[tuple[float, float]], pb: list[tuple[float, float]]) -> float:
    best = math.inf
    for pts, q in ((pa, pb), (pb, pa)):
        for i in range(4):
            (ax, ay), (bx, by) = q[i], q[(i + 1) % 4]
            ex, ey = bx - ax, by - ay
            ee = max(ex * ex + ey * ey, 1e-18)
            for px, py in pts:
                t = min(max(((px - ax) * ex + (py - ay) * ey) / ee, 0.0), 1.0)
                best = min(best, math.hypot(px - (ax + t * ex), py - (ay + t * ey)))
    return best
