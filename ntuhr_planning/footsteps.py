"""The footstep generator (report, section 2).

From a planned path of poses (x, y, heading) to alternating left/right sole poses:

1. walk the path segment by segment (consecutive poses);
2. measure each segment's length ``l`` and heading change ``dtheta``;
3. a segment with ``l <= L_max2`` and ``|dtheta| <= theta_max2`` becomes one step;
4. otherwise it is interpolated: ``n = max(ceil(l / L_max1), ceil(|dtheta| / theta_max1))``
   equal sub-steps (the bound that is exceeded decides), headings linear along the segment
   and positions on its circular arc when it is one (the planner's controls are arcs), on
   the straight segment otherwise. ``L_max1 < L_max2`` and ``theta_max1 < theta_max2`` act as a hysteresis:
   a step a little over the nominal bound is kept whole instead of leaving a tiny remainder;
5. each step has a centre ``c`` on the path and the path's heading there (the planner's
   heading is the tangent of its arcs), giving the tangent ``t = (cos, sin)`` and the normal
   ``n = (-sin, cos)``;
6. sides alternate, starting with ``first_side`` (``"auto"``: the foot on the inside of the
   first turn, left when the path starts straight);
7. the sole centre is ``c + W/2 n`` for the left foot and ``c - W/2 n`` for the right, with the
   sole's long axis along ``t`` (foot pads along the path direction);
8. at the goal, the trailing foot is brought beside the leading one: the last two footsteps
   are a left and a right sole side by side at the goal pose. Where the search's last
   segment to the goal points sideways (the tree stops within a tolerance of the goal and
   joins it straight), the robot walks forward to beside the goal and side-steps the rest,
   each pair led by the foot on the side of travel (a biped's feet must not cross); in a
   tight turn the inner sole's toe swings towards the other foot: a landing sole is moved
   outward, by at most ``MAX_WIDENING_M`` (1 cm), to keep ``PLANNER_SOLE_CLEARANCE_M`` from the
   stance sole (so a step's foot-to-foot distance may exceed its bound by that much);
9. every sole rectangle is checked against the map's obstacles (the raw map, not the
   C-space): a footstep that cannot be placed raises :class:`FootstepError` naming it.

The bounds are :class:`ntuhr_description.feet.FootstepLimits` (the walker checks the same
object), with NTUHR-II's defaults: W = 0.08 m, the URDF's sole 0.10 x 0.06 m, L_max1 =
0.06 m, L_max2 = 0.08 m, theta_max1 = 0.2 rad, theta_max2 = 0.35 rad.

``FootstepLimits(mode="report")`` (:meth:`FootstepLimits.report`) places the step centres as
the report's steps 1-8 write them instead of steps 1-4 above (docs/report.md):

* step 1: L_max1 and theta_max1 are the upper bounds of one step (the reading chosen: the
  report's step 1 names them the maximum; our default above flips the roles), L_max2 <= L_max1
  and theta_max2 <= theta_max1 the lengths up to which short segments are merged;
* steps 2-6: from a *reference point* (the start, then each step placed), a *compared point*
  moves along the path's poses while it stays within L_max2 and theta_max2 of the reference;
  the last pose that does is the next step (several short segments merge into one step);
* step 7: a next pose beyond L_max2 / theta_max2 but within L_max1 / theta_max1 is one step;
* step 8: a next pose beyond L_max1 or theta_max1 is not reached in one step: the point of the
  path exactly L_max1 (or theta_max1, whichever comes first) from the reference is the step,
  and the scan continues from there;

then the same tangent / normal, sides, goal pair and checks as above (5-9).
"""

from __future__ import annotations

import math

import numpy as np

from ntuhr_common.geometry import wrap_angle
from ntuhr_common.types import Footstep
from ntuhr_description.feet import PLANNER_SOLE_CLEARANCE_M, FootstepLimits, sole_corners, soles_gap

from .errors import FootstepError
from .grid import ConfigurationSpace

#: a goal this far beside the search's last pose is reached by side steps [m]
LATERAL_TOLERANCE_M = 0.005
#: lateral shift of one side-step pair [m] (within NTUHR-II's sideways reach)
SIDE_STEP_MAX_M = 0.03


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
    if limits.mode == "report":
        return _report_centres(path, limits)
    out: list[tuple[float, float, float]] = []
    for (x0, y0, t0), (x1, y1, t1) in zip(path[:-1], path[1:], strict=True):
        length = math.hypot(x1 - x0, y1 - y0)
        dtheta = wrap_angle(t1 - t0)
        if length < 1e-9 and abs(dtheta) < 1e-9:
            continue
        # (1e-9 below: a 0.12 m stride measured between rounded poses is 0.12000000000000001 m,
        # and must stay two 0.06 m steps, not become three)
        n_len = 1 if length <= limits.step_max2_m else math.ceil(length / limits.step_max1_m - 1e-9)
        n_turn = 1 if abs(dtheta) <= limits.turn_max2_rad else math.ceil(abs(dtheta) / limits.turn_max1_rad - 1e-9)
        n = max(n_len, n_turn)
        # A segment whose chord points along its mean heading is a circular arc (the
        # planner's controls): its steps are placed on the arc, each along its tangent.
        # Placed on the chord instead, the first steps of a sharp arc would move sideways
        # of their heading, and the feet would close in on each other.
        chord = math.atan2(y1 - y0, x1 - x0)
        on_arc = abs(dtheta) > 1e-6 and length > 1e-9 and abs(wrap_angle(chord - (t0 + dtheta / 2))) < 0.05
        radius = length / (2.0 * math.sin(dtheta / 2.0)) if on_arc else 0.0
        for j in range(1, n + 1):
            f = j / n
            if on_arc and j < n:
                a = t0 + f * dtheta
                out.append((x0 + radius * (math.sin(a) - math.sin(t0)),
                            y0 + radius * (math.cos(t0) - math.cos(a)), wrap_angle(a)))
            else:
                out.append((x0 + f * (x1 - x0), y0 + f * (y1 - y0), wrap_angle(t0 + f * dtheta)))
    if not out:
        out.append(tuple(path[-1]))  # type: ignore[arg-type]
    return np.asarray(out)


def _segment_pose(p0: np.ndarray, p1: np.ndarray, f: float) -> tuple[float, float, float]:
    """The pose a fraction ``f`` in [0, 1] along the path segment p0 -> p1: on its circular arc
    when it is one (a chord along the mean heading: the planner's controls), on the chord
    otherwise; the heading changes linearly."""
    x0, y0, t0 = (float(v) for v in p0)
    x1, y1, t1 = (float(v) for v in p1)
    dtheta = wrap_angle(t1 - t0)
    length = math.hypot(x1 - x0, y1 - y0)
    chord = math.atan2(y1 - y0, x1 - x0)
    if f >= 1.0:
        return x1, y1, wrap_angle(t0 + dtheta)
    if abs(dtheta) > 1e-6 and length > 1e-9 and abs(wrap_angle(chord - (t0 + dtheta / 2))) < 0.05:
        radius = length / (2.0 * math.sin(dtheta / 2.0))
        a, a1 = t0 + f * dtheta, t0 + dtheta
        # the arc from p0's heading, with the (small) miss of p1 at its end spread along it
        ex = x1 - (x0 + radius * (math.sin(a1) - math.sin(t0)))
        ey = y1 - (y0 + radius * (math.cos(t0) - math.cos(a1)))
        return (x0 + radius * (math.sin(a) - math.sin(t0)) + f * ex,
                y0 + radius * (math.cos(t0) - math.cos(a)) + f * ey, wrap_angle(a))
    return x0 + f * (x1 - x0), y0 + f * (y1 - y0), wrap_angle(t0 + f * dtheta)


def _is_control(p0: np.ndarray, p1: np.ndarray) -> bool:
    """True for a segment the controls make: an arc or a straight stride (the chord along the
    mean heading) or a turn in place."""
    length = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
    if length < 1e-9:
        return True
    mean = p0[2] + wrap_angle(p1[2] - p0[2]) / 2
    return abs(wrap_angle(math.atan2(p1[1] - p0[1], p1[0] - p0[0]) - mean)) < 0.05


def _report_centres(path: np.ndarray, limits: FootstepLimits) -> np.ndarray:
    """The report's steps 2-8 (module docstring): the reference / compared point scan."""
    tol = 1e-12

    def within(ref: tuple[float, float, float], p: tuple[float, float, float] | np.ndarray,
               length: float, turn: float) -> bool:
        return (math.hypot(p[0] - ref[0], p[1] - ref[1]) <= length + tol
                and abs(wrap_angle(p[2] - ref[2])) <= turn + tol)

    n = path.shape[0]
    join: list[tuple[float, float, float]] = []
    if n >= 2 and not _is_control(path[-2], path[-1]):
        # the planner joins the goal from the tree's last node with a straight segment of any
        # heading change (the report's tree ends in the goal region): equal pieces within the
        # merge bounds, as the default cuts a segment, not steps of exactly theta_max1 that
        # also move sideways (those close the soles on each other)
        (x0, y0, t0), (x1, y1, t1) = path[-2], path[-1]
        dtheta = wrap_angle(t1 - t0)
        m = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / limits.step_max2_m - 1e-9),
                math.ceil(abs(dtheta) / limits.turn_max2_rad - 1e-9))
        join = [(x0 + (x1 - x0) * j / m, y0 + (y1 - y0) * j / m, t0 + dtheta * j / m) for j in range(1, m + 1)]
        path, n = path[:-1], n - 1
    ref: tuple[float, float, float] = tuple(float(v) for v in path[0])  # type: ignore[assignment]
    seg, frac = 0, 0.0  # the reference lies a fraction frac along segment seg (path[seg] -> path[seg + 1])
    out: list[tuple[float, float, float]] = []
    while seg < n - 1:
        k = seg + 1  # steps 4-6: the compared point runs over the following poses while it can merge
        last = None
        while k < n and within(ref, path[k], limits.step_max2_m, limits.turn_max2_rad):
            last, k = k, k + 1
        if last is not None:
            ref, seg, frac = tuple(float(v) for v in path[last]), last, 0.0  # type: ignore[assignment]
        elif within(ref, path[seg + 1], limits.step_max1_m, limits.turn_max1_rad):  # step 7: one step
            ref, seg, frac = tuple(float(v) for v in path[seg + 1]), seg + 1, 0.0  # type: ignore[assignment]
        else:  # step 8: the point exactly L_max1 / theta_max1 from the reference, and on from there
            def over(f: float, s: int = seg, r: tuple[float, float, float] = ref) -> bool:
                return not within(r, _segment_pose(path[s], path[s + 1], f), limits.step_max1_m,
                                  limits.turn_max1_rad)

            grid = np.linspace(frac, 1.0, 65)  # grid[0] is the reference (within), grid[-1] the pose (over)
            i = next(i for i in range(1, grid.size) if over(float(grid[i])))
            lo, hi = float(grid[i - 1]), float(grid[i])
            for _ in range(60):  # bisection to where the bound is met exactly
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if over(mid) else (mid, hi)
            ref, frac = _segment_pose(path[seg], path[seg + 1], lo), lo
            if frac >= 1.0 - 1e-12:
                seg, frac = seg + 1, 0.0
        if not out or any(abs(a - b) > 1e-12 for a, b in zip(out[-1], ref, strict=True)):
            out.append(ref)
    out.extend(join)
    if not out:
        out.append(tuple(float(v) for v in path[-1]))  # type: ignore[arg-type]
    arr = np.asarray(out)
    arr[:, 2] = wrap_angle(arr[:, 2])
    return arr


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


def with_stance_pair(steps: list[Footstep], start: tuple[float, float, float],
                     limits: FootstepLimits | None = None) -> list[Footstep]:
    """``steps`` led by the stance pair they were planned from: the ``/footsteps`` contract.

    The pair is the two soles W/2 either side of the start pose (x, y, yaw), ordered so that
    sides still alternate (the foot that steps first comes first). A walker compares that
    pair with where the robot's feet are and moves the plan by the difference; without it,
    the first steps of a turn in place (a few millimetres and up to 0.35 rad from the feet)
    would pass for the stance, and the whole plan would be turned by their heading."""
    if not steps:
        return []
    limits = limits or FootstepLimits()
    x, y, yaw = (float(v) for v in start)
    half = limits.foot_separation_m / 2
    nx, ny = -math.sin(yaw), math.cos(yaw)
    feet = {"left": Footstep("left", x + half * nx, y + half * ny, yaw),
            "right": Footstep("right", x - half * nx, y - half * ny, yaw)}
    first = steps[0].side
    other = "right" if first == "left" else "left"
    return [feet[first], feet[other], *steps]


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
    path = np.asarray(path, dtype=np.float64)
    lateral = 0.0
    if path.ndim == 2 and path.shape[0] >= 2 and path.shape[1] == 3 and np.isfinite(path).all():
        # The search ends near the goal and joins it with a straight segment that can point
        # sideways; a biped walks it as forward steps to beside the goal, then side steps
        # (led by the foot on the side of travel), never as a diagonal the feet cross on.
        gx, gy, gyaw = path[-1]
        px, py, pyaw = path[-2]
        lateral = -(gx - px) * math.sin(gyaw) + (gy - py) * math.cos(gyaw)
        chord = math.atan2(gy - py, gx - px)
        arc = abs(wrap_angle(chord - (pyaw + wrap_angle(gyaw - pyaw) / 2))) < 0.05  # a control's arc: walkable
        if abs(lateral) > LATERAL_TOLERANCE_M and not arc:
            mid = (gx + lateral * math.sin(gyaw), gy - lateral * math.cos(gyaw), gyaw)
            path = np.vstack([path[:-1], mid])
        else:
            lateral = 0.0
    centres = step_centres(path, limits)
    side = limits.first_side
    if side == "auto":
        first_turn = next((wrap_angle(b - a) for a, b in zip(path[:-1, 2], path[1:, 2], strict=False) if abs(wrap_angle(b - a)) > 1e-6), 0.0)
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
    if lateral:
        lead = "left" if lateral > 0 else "right"
        if side != lead:  # the trailing foot joins first, so the leading foot steps out
            steps.append(place(side, gx, gy, gyaw))
        n = math.ceil(abs(lateral) / SIDE_STEP_MAX_M)
        nx, ny = -math.sin(gyaw), math.cos(gyaw)
        for k in range(1, n + 1):
            cx, cy = gx + nx * lateral * k / n, gy + ny * lateral * k / n
            steps.append(place(lead, cx, cy, gyaw))
            steps.append(place("right" if lead == "left" else "left", cx, cy, gyaw))
    else:
        steps.append(place(side, gx, gy, gyaw))  # the trailing foot joins the leading one

    steps = _keep_soles_apart(steps, limits)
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


#: the most a landing sole is moved outward to keep that gap [m]
MAX_WIDENING_M = 0.01


def _keep_soles_apart(steps: list[Footstep], limits: FootstepLimits) -> list[Footstep]:
    """Move a landing sole outward (along its own normal) until it keeps ``PLANNER_SOLE_CLEARANCE_M``
    from the stance sole: in a turn the inner sole's toe swings towards the other foot."""

    def outward(f: Footstep, d: float) -> Footstep:
        sign = 1.0 if f.side == "left" else -1.0
        return Footstep(f.side, f.x - d * math.sin(f.yaw) * sign, f.y + d * math.cos(f.yaw) * sign, f.yaw)

    out = list(steps[:1])
    widened = [0.0]  # how far each sole was moved outward [m]
    for s in steps[1:]:
        moved = 0.0
        while out[-1].side != s.side and soles_gap(*sole_corners([s, out[-1]], limits.sole_length_m,
                                                                 limits.sole_width_m)) < PLANNER_SOLE_CLEARANCE_M:
            if moved >= MAX_WIDENING_M - 1e-12:
                raise FootstepError(
                    f"footstep {len(out)} ({s.side} sole at ({s.x:.3f}, {s.y:.3f}), yaw {s.yaw:.3f}) "
                    f"overlaps the stance sole even {MAX_WIDENING_M * 1000:.0f} mm further out: the turn is too sharp"
                )
            s = outward(s, 0.002)
            moved += 0.002
        out.append(s)
        widened.append(moved)
    if len(out) >= 2 and widened[-1] != widened[-2]:
        # the goal pair stays centred on the goal: the less widened sole moves out as far as the
        # other (outward only takes a sole farther from the other foot and from its own stance)
        w = max(widened[-2:])
        out[-2], out[-1] = outward(out[-2], w - widened[-2]), outward(out[-1], w - widened[-1])
    return out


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
    t = wrap_angle(np.diff(c[:, 2]))
    return np.stack([d, np.abs(t)], axis=1)
