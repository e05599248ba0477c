"""The footstep generator (report, section 2).

From a planned path of poses (x, y, heading) to alternating left/right sole poses:

1. walk the path segment by segment (consecutive poses);
2. measure each segment's length ``l`` and heading change ``dtheta``;
3. a segment with ``l <= L_max2`` and ``|dtheta| <= theta_max2`` becomes one step;
4. otherwise it is interpolated: ``n = max(ceil(l / L_max1), ceil(|dtheta| / theta_max1))``
   equal sub-steps (the bound that is exceeded decides), positions and headings linear
   along the segment. ``L_max1 < L_max2`` and ``theta_max1 < theta_max2`` act as a hysteresis:
   a step a little over the nominal bound is kept whole instead of leaving a tiny remainder;
5. each step has a centre ``c`` on the path and the path's heading there (the planner's
   heading is the tangent of its arcs), giving the tangent ``t = (cos, sin)`` and the normal
   ``n = (-sin, cos)``;
6. sides alternate, starting with ``first_side`` (``"auto"``: the foot on the inside of the
   first turn, left when the path starts straight);
7. the sole centre is ``c + W/2 n`` for the left foot and ``c - W/2 n`` for the right, with the
   sole's long axis along ``t`` (foot pads along the path direction);
8. at the goal, the trailing foot is brought beside the leading one: the last two footsteps
   are a left and a right sole side by side at the goal pose;
9. every sole rectangle is checked against the map's obstacles (the raw map, not the
   C-space): a footstep that cannot be placed raises :class:`FootstepError` naming it.

Defaults are NTUHR-II's: W = 0.08 m, sole 0.10 x 0.06 m, L_max1 = 0.06 m, L_max2 = 0.08 m,
theta_max1 = 0.2 rad, theta_max2 = 0.35 rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ntuhr_bringup.datatypes import Footstep

from .errors import FootstepError
from .grid import ConfigurationSpace


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class FootstepLimits:
    """Step bounds and foot geometry [m, rad]; validated on construction."""

    step_max1_m: float = 0.06  # L_max1: longest sub-step of an interpolated segment
    step_max2_m: float = 0.08  # L_max2: longest step kept whole
    turn_max1_rad: float = 0.2  # theta_max1
    turn_max2_rad: float = 0.35  # theta_max2
    foot_separation_m: float = 0.08  # W, between the two sole centres
    sole_length_m: float = 0.10
    sole_width_m: float = 0.06
    first_side: Literal["left", "right", "auto"] = "auto"

    def __post_init__(self) -> None:
        for name in (
            "step_max1_m",
            "step_max2_m",
            "turn_max1_rad",
            "turn_max2_rad",
            "foot_separation_m",
            "sole_length_m",
            "sole_width_m",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} {v!r} must be a positive number")
        if not self.step_max1_m < self.step_max2_m:
            raise ValueError(f"need L_max1 < L_max2, got {self.step_max1_m} >= {self.step_max2_m} m")
        if not self.turn_max1_rad < self.turn_max2_rad:
            raise ValueError(f"need theta_max1 < theta_max2, got {self.turn_max1_rad} >= {self.turn_max2_rad} rad")
        if self.turn_max2_rad >= math.pi:
            raise ValueError(f"theta_max2 {self.turn_max2_rad} rad must be below pi")
        if self.foot_separation_m < self.sole_width_m:
            raise ValueError(
                f"foot separation {self.foot_separation_m} m is less than the sole width "
                f"{self.sole_width_m} m: the soles would overlap"
            )
        if self.first_side not in ("left", "right", "auto"):
            raise ValueError(f"first_side {self.first_side!r} must be 'left', 'right' or 'auto'")


def step_centres(path: np.ndarray, limits: FootstepLimits) -> np.ndarray:
    """Steps 1-5: the (M, 3) centre poses of the footsteps after the start, the goal last.

    ``path`` is (N, 3) [m, m, rad], N >= 1, start first. Zero-length, zero-turn segments
    are skipped; the goal pose is the last row (repeated once if the path has one pose).
    """
    path = np.asarray(path, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 3 or path.shape[0] < 1:
        raise ValueError(f"path must be an (N, 3) array of (x, y, yaw) with N >= 1, got shape {path.shape}")
    if not np.isfinite(path).all():
        raise ValueError("path has non-finite values")
    out: list[tuple[float, float, float]] = []
    for (x0, y0, t0), (x1, y1, t1) in zip(path[:-1], path[1:], strict=True):
        length = math.hypot(x1 - x0, y1 - y0)
        dtheta = _wrap(t1 - t0)
        if length < 1e-9 and abs(dtheta) < 1e-9:
            continue
        n_len = 1 if length <= limits.step_max2_m else math.ceil(length / limits.step_max1_m)
        n_turn = 1 if abs(dtheta) <= limits.turn_max2_rad else math.ceil(abs(dtheta) / limits.turn_max1_rad)
        n = max(n_len, n_turn)
        for j in range(1, n + 1):
            f = j / n
            out.append((x0 + f * (x1 - x0), y0 + f * (y1 - y0), _wrap(t0 + f * dtheta)))
    if not out:
        out.append(tuple(path[-1]))  # type: ignore[arg-type]
    return np.asarray(out)


def sole_corners(steps: list[Footstep], limits: FootstepLimits) -> np.ndarray:
    """(M, 4, 2) corners [m] of each sole rectangle (for plots and checks)."""
    hl, hw = limits.sole_length_m / 2, limits.sole_width_m / 2
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    out = np.empty((len(steps), 4, 2))
    for i, s in enumerate(steps):
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        out[i] = np.array([s.x, s.y]) + local @ np.array([[c, sn], [-sn, c]])
    return out


def sole_points(steps: list[Footstep], limits: FootstepLimits, spacing_m: float) -> np.ndarray:
    """(M, K, 2) points covering each sole rectangle, edges included, at most ``spacing_m`` apart."""
    nx = max(2, math.ceil(limits.sole_length_m / spacing_m) + 1)
    ny = max(2, math.ceil(limits.sole_width_m / spacing_m) + 1)
    u, v = np.meshgrid(
        np.linspace(-limits.sole_length_m / 2, limits.sole_length_m / 2, nx),
        np.linspace(-limits.sole_width_m / 2, limits.sole_width_m / 2, ny),
    )
    local = np.stack([u.ravel(), v.ravel()], axis=1)  # (K, 2)
    pose = np.array([[s.x, s.y, s.yaw] for s in steps]).reshape(-1, 3)
    c, sn = np.cos(pose[:, 2])[:, None], np.sin(pose[:, 2])[:, None]
    px = pose[:, 0:1] + c * local[None, :, 0] - sn * local[None, :, 1]
    py = pose[:, 1:2] + sn * local[None, :, 0] + c * local[None, :, 1]
    return np.stack([px, py], axis=-1)


def generate_footsteps(
    path: np.ndarray,
    limits: FootstepLimits | None = None,
    cspace: ConfigurationSpace | None = None,
) -> list[Footstep]:
    """Footsteps in walking order along ``path`` ((N, 3) [m, m, rad], start first).

    The last two footsteps stand side by side at the goal (the path's last pose). With a
    ``cspace``, every sole rectangle must lie in free cells of its raw map (unknown cells
    count as obstacles unless the C-space says otherwise).

    Raises
    ------
    ValueError
        A malformed path.
    FootstepError
        A sole overlaps an obstacle or leaves the map; the message names the step.
    """
    limits = limits or FootstepLimits()
    centres = step_centres(path, limits)
    side = limits.first_side
    if side == "auto":
        first_turn = next((_wrap(b - a) for a, b in zip(path[:-1, 2], path[1:, 2], strict=False) if abs(_wrap(b - a)) > 1e-6), 0.0)
        side = "right" if first_turn < 0 else "left"
    half = limits.foot_separation_m / 2
    steps: list[Footstep] = []

    def place(side: str, cx: float, cy: float, yaw: float) -> Footstep:
        sign = 1.0 if side == "left" else -1.0
        return Footstep(side, float(cx - sign * half * math.sin(yaw)), float(cy + sign * half * math.cos(yaw)), float(yaw))  # type: ignore[arg-type]

    for cx, cy, yaw in centres:
        steps.append(place(side, cx, cy, yaw))
        side = "right" if side == "left" else "left"
    gx, gy, gyaw = centres[-1]
    steps.append(place(side, gx, gy, gyaw))  # the trailing foot joins the leading one

    if cspace is not None:
        pts = sole_points(steps, limits, cspace.resolution / 3.0)
        free = cspace.points_free(pts, raw=True)  # (M, K)
        bad = np.flatnonzero(~free.all(axis=1))
        if bad.size:
            k = int(bad[0])
            s = steps[k]
            px, py = pts[k][~free[k]][0]
            row, col = cspace.omap.world_to_cell(px, py)
            where = "leaves the map" if not cspace.omap.contains(px, py) else f"overlaps an obstacle at cell ({row}, {col})"
            raise FootstepError(
                f"footstep {k} of {len(steps)} ({s.side} sole at ({s.x:.3f}, {s.y:.3f}), yaw {s.yaw:.3f}) {where}"
            )
    return steps


def step_metrics(steps: list[Footstep], limits: FootstepLimits) -> np.ndarray:
    """(M - 1, 2): for each footstep after the first, the centre displacement [m] and heading change [rad]
    from the previous footstep (the quantities the bounds limit)."""
    half = limits.foot_separation_m / 2
    c = np.array(
        [
            (s.x + (1 if s.side == "left" else -1) * half * math.sin(s.yaw),
             s.y - (1 if s.side == "left" else -1) * half * math.cos(s.yaw), s.yaw)
            for s in steps
        ]
    ).reshape(-1, 3)
    d = np.hypot(np.diff(c[:, 0]), np.diff(c[:, 1]))
    t = (np.diff(c[:, 2]) + math.pi) % (2 * math.pi) - math.pi
    return np.stack([d, np.abs(t)], axis=1)
