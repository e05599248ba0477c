"""The whole planning pipeline on one map: C-space, NF1-guided RRT, footsteps.

:class:`FootstepPlanner` is what the CLI, the node and the benchmark call: it keeps the
configuration space and the NF1 graph of its map, so that a new goal costs one Dijkstra
plus the RRT, and returns the path with its footsteps.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ntuhr_common.types import Footstep, OccupancyMap, Pose2D
from ntuhr_description.feet import FootstepLimits

from .footsteps import generate_footsteps
from .grid import ConfigurationSpace
from .rrt import PlanResult, RRTConfig, RRTPlanner


@dataclass(frozen=True)
class PlannerConfig:
    """Everything that defines a plan besides the map, start, goal, seed and time budget."""

    footprint_radius_m: float = 0.12
    unknown_is_free: bool = False
    #: a goal the C-space blocks is moved to the nearest free point within this [m] (navfn's
    #: ``tolerance``): a stray cell of a sensed map next to the goal must not refuse it; 0 = off
    goal_search_radius_m: float = 0.0
    rrt: RRTConfig = field(default_factory=RRTConfig)
    footsteps: FootstepLimits = field(default_factory=FootstepLimits)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.footprint_radius_m) and self.footprint_radius_m >= 0):
            raise ValueError(f"footprint radius {self.footprint_radius_m} m must be finite and >= 0")
        if not (math.isfinite(self.goal_search_radius_m) and self.goal_search_radius_m >= 0):
            raise ValueError(f"goal search radius {self.goal_search_radius_m} m must be finite and >= 0")
        # The C-space must keep the soles off obstacles wherever the path goes.
        lim = self.footsteps
        reach = math.hypot(lim.foot_separation_m / 2 + lim.sole_width_m / 2, lim.sole_length_m / 2)
        if self.footprint_radius_m and self.footprint_radius_m < reach:
            raise ValueError(
                f"footprint radius {self.footprint_radius_m} m is smaller than the soles' reach "
                f"{reach:.3f} m from the path: footsteps would overlap obstacles"
            )


@dataclass
class FootstepPlan:
    result: PlanResult
    footsteps: list[Footstep]
    goal: Pose2D | None = None  #: the goal planned to (the requested one, or where it was moved)
    goal_moved_m: float = 0.0  #: how far the requested goal was moved to a free point [m]

    @property
    def path(self) -> np.ndarray:
        return self.result.path


class FootstepPlanner:
    """Plans on one map; build a new one when the map changes."""

    def __init__(self, omap: OccupancyMap, config: PlannerConfig | None = None) -> None:
        self.config = config or PlannerConfig()
        self.omap = omap
        self.cspace = ConfigurationSpace(
            omap, footprint_radius_m=self.config.footprint_radius_m, unknown_is_free=self.config.unknown_is_free
        )
        self.rrt = RRTPlanner(self.cspace, self.config.rrt)

    def plan(
        self,
        start: Pose2D,
        goal: Pose2D,
        *,
        rng: np.random.Generator,
        time_limit_s: float,
        clock: Callable[[], float] = time.perf_counter,
        should_stop: Callable[[], bool] | None = None,
    ) -> FootstepPlan:
        """Plan a path and its footsteps; raises the :mod:`ntuhr_planning.errors` family.

        A goal the C-space blocks is first moved to the nearest free point within
        ``goal_search_radius_m`` (when there is one; else the planner's GoalOccupied stands)."""
        target = self.free_goal_near(goal)
        result = self.rrt.plan(
            start, target, rng=rng, time_limit_s=time_limit_s, clock=clock, should_stop=should_stop
        )
        steps = generate_footsteps(result.path, self.config.footsteps, self.cspace)
        return FootstepPlan(result, steps, target, math.hypot(target.x - goal.x, target.y - goal.y))

    def free_goal_near(self, goal: Pose2D) -> Pose2D:
        """``goal`` if the C-space has it free, else the nearest free cell centre within
        ``goal_search_radius_m`` (same heading), else ``goal`` (the search will say why)."""
        cs, r = self.cspace, self.config.goal_search_radius_m
        if r <= 0 or not cs.omap.contains(goal.x, goal.y) or cs.point_free(goal.x, goal.y):
            return goal
        n = int(math.ceil(r / cs.omap.resolution))
        row, col = cs.omap.world_to_cell(goal.x, goal.y)
        rr, cc = np.mgrid[max(row - n, 0) : min(row + n + 1, cs.shape[0]), max(col - n, 0) : min(col + n + 1, cs.shape[1])]
        keep = cs.free[rr, cc]
        xs, ys = cs.omap.cell_to_world(rr[keep], cc[keep])  # the free cell centres around it
        d = np.hypot(xs - goal.x, ys - goal.y)
        for i in np.argsort(d, kind="stable"):  # nearest first
            if d[i] > r:
                break
            x, y = float(xs[i]), float(ys[i])
            if cs.point_free(x, y):
                return Pose2D(x, y, goal.yaw)
        return goal


def heading_along_nf(
    planner: FootstepPlanner, start_xy: tuple[float, float], goal_xy: tuple[float, float], lookahead_cells: int = 4
) -> float:
    """A start heading for problems that have none (Moving AI scenarios): the direction of the
    NF1 descent from the start, ``lookahead_cells`` cells ahead (the straight line to the goal
    when the start is unreachable). Part of the problem definition, not of planning time."""
    from .nf1 import descend

    cs = planner.cspace
    srow, scol = cs.omap.world_to_cell(*start_xy)
    grow, gcol = cs.omap.world_to_cell(*goal_xy)
    straight = math.atan2(goal_xy[1] - start_xy[1], goal_xy[0] - start_xy[0])
    if not (cs.free[srow, scol] and cs.free[grow, gcol]):
        return straight
    nf = planner.rrt.graph.navigation_function((grow, gcol))
    try:
        cells = descend(nf, (srow, scol), connectivity=planner.rrt.graph.connectivity)
    except ValueError:
        return straight
    if len(cells) < 2:
        return straight
    r, c = cells[min(lookahead_cells, len(cells) - 1)]
    return math.atan2(r - srow, c - scol)


def remaining_path_free(cspace: ConfigurationSpace, path: np.ndarray, position: tuple[float, float],
                        spacing_m: float | None = None) -> bool:
    """True when ``path`` ((N, >= 2) [m]) is still collision-free in ``cspace`` from its point
    nearest ``position`` onwards (checked densely, every ``spacing_m``, default half a cell).

    A walking robot keeps its plan while this holds: replanning on every map update would
    restart the walk from a pose the robot has already left behind.
    """
    xy = np.asarray(path, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[0] == 0 or xy.shape[1] < 2:
        raise ValueError(f"path must be an (N, 2+) array, got shape {xy.shape}")
    xy = xy[:, :2]
    i = int(np.argmin(np.hypot(xy[:, 0] - position[0], xy[:, 1] - position[1])))
    rest = xy[i:]
    step = spacing_m if spacing_m is not None else cspace.resolution / 2
    if not step > 0:
        raise ValueError(f"spacing {step} m must be positive")
    pts = [rest[:1]]
    for a, b in zip(rest[:-1], rest[1:], strict=True):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / step))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        pts.append(a + t * (b - a))
    return bool(cspace.points_free(np.concatenate(pts)).all())


def with_disc_free(omap: OccupancyMap, x: float, y: float, radius_m: float) -> OccupancyMap:
    """A copy of ``omap`` whose cells within ``radius_m`` of (x, y) are free.

    The robot stands there, so nothing else can: a map built online that shows an obstacle
    under the robot (a wrong stereo match, the robot's own feet) must not stop planning.
    """
    data = omap.data.copy()
    res = omap.resolution
    r = int(math.ceil(radius_m / res)) + 1
    row, col = omap.world_to_cell(x, y)
    rows = np.arange(row - r, row + r + 1)
    cols = np.arange(col - r, col + r + 1)
    rr, cc = np.meshgrid(rows, cols, indexing="ij")
    cx = omap.origin_x + (cc + 0.5) * res
    cy = omap.origin_y + (rr + 0.5) * res
    inside = (rr >= 0) & (rr < omap.height) & (cc >= 0) & (cc < omap.width)
    near = inside & (np.hypot(cx - x, cy - y) <= radius_m + res / 2)
    data[rr[near], cc[near]] = 0
    return OccupancyMap(data, res, omap.origin_x, omap.origin_y, omap.origin_yaw, omap.frame_id)


def warm_up() -> float:
    """Pay what the first plan of a process pays once, on a 1 m room: OpenCV's import (the
    C-space), both compiled NF1 waves (from numba's cache, or compiled on a machine's first
    use), the RRT and the footstep generator; returns the seconds it took. A node calls it at
    start, so that its first goal costs what every later one does."""
    from .nf1 import GridGraph
    from .wave import warm_up as warm_waves

    t0 = time.perf_counter()
    warm_waves()
    data = np.zeros((20, 20), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    omap = OccupancyMap(data=data, resolution=0.05)
    planner = FootstepPlanner(with_disc_free(omap, 0.3, 0.5, 0.12), PlannerConfig())
    planner.plan(Pose2D(0.3, 0.5, 0.0), Pose2D(0.7, 0.5, 0.0), rng=np.random.default_rng(0), time_limit_s=10.0)
    GridGraph(planner.cspace.free, connectivity=8).navigation_function((10, 10))
    return time.perf_counter() - t0
