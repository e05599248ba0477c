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

from ntuhr_bringup.datatypes import Footstep, OccupancyMap, Pose2D

from .footsteps import FootstepLimits, generate_footsteps
from .grid import ConfigurationSpace
from .rrt import PlanResult, RRTConfig, RRTPlanner


@dataclass(frozen=True)
class PlannerConfig:
    """Everything that defines a plan besides the map, start, goal, seed and time budget."""

    footprint_radius_m: float = 0.12
    unknown_is_free: bool = False
    rrt: RRTConfig = field(default_factory=RRTConfig)
    footsteps: FootstepLimits = field(default_factory=FootstepLimits)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.footprint_radius_m) and self.footprint_radius_m >= 0):
            raise ValueError(f"footprint radius {self.footprint_radius_m} m must be finite and >= 0")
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
        """Plan a path and its footsteps; raises the :mod:`ntuhr_planning.errors` family."""
        result = self.rrt.plan(
            start, goal, rng=rng, time_limit_s=time_limit_s, clock=clock, should_stop=should_stop
        )
        steps = generate_footsteps(result.path, self.config.footsteps, self.cspace)
        return FootstepPlan(result, steps)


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
        cells = descend(nf, (srow, scol))
    except ValueError:
        return straight
    if len(cells) < 2:
        return straight
    r, c = cells[min(lookahead_cells, len(cells) - 1)]
    return math.atan2(r - srow, c - scol)
