"""RRT over (x, y, heading) with a discrete control set (report, section 1, Tables 1 and 2).

BUILD_RRT (Table 1): each iteration picks a target, the goal with probability
``goal_bias`` and otherwise a uniform sample of the free configuration space, and calls
EXTEND toward it. EXTEND (Table 2) takes the tree node nearest the target by the metric
DISTANCE, applies *every* control of the discrete set U to it, and keeps the collision-free
result nearest the target.

DISTANCE is either

* ``"l2"``: the Euclidean distance over (x, y, w cos heading, w sin heading), i.e. position
  plus ``w`` times the chord of the heading difference (``heading_weight_m``); toward the
  goal, whose heading is free within the tolerance, position only; or
* ``"nf"``: the navigation function NF1 (:mod:`ntuhr_planning.nf1`), read bilinearly
  between cell centres. For goal-directed expansion the node chosen is the one with the
  least NF1 value (a heap), and the control kept is the one whose end has the least NF1
  value (as the report does); random targets use L2.

Faithful details and the few additions, each a config field:

* A control is an arc of constant curvature: ``(length_m, turn_rad)``. The default U is the
  report's {(2.0, 0), (1.4, +pi/6), (1.4, -pi/6)} in units of NTUHR-II's nominal step
  (0.06 m): a straight stride of 0.12 m and two 0.084 m turning arcs. A control of length 0
  is a turn in place (:data:`TURN_IN_PLACE`), which a humanoid can do and the report's U lacks:
  without it a robot that starts facing a wall cannot move.
* Collision checking sweeps the footprint disc along the whole arc against the map's
  obstacle squares (exactly, :meth:`ConfigurationSpace.point_checker`), with samples every
  ``sweep_step_m``. Between two samples the swept disc can graze an obstacle by at most
  ``step^2 / (8 r)``: the default step, a quarter of the footprint radius ``r``, bounds
  that at ``r / 128`` (0.9 mm for NTUHR-II), whatever the map's resolution.
* Each (node, control) pair is tried once: failed and used controls are memoised in a bit
  mask, and a node whose controls are all spent is *exhausted* and never chosen again (the
  report's backtracking: the search falls back to the next-best node).
* ``prune_revisits``: a new node whose (x, y, heading) bin is already in the tree is
  rejected as a duplicate. With the memo this bounds the tree and makes the search
  resolution-complete on the lattice the controls generate.
* ``random_control_probability``: RRT with best-input extension is not probabilistically
  complete (Kunz and Stilman, WAFR 2014). With this probability an iteration instead
  applies a *random* untried control to the L2-nearest node of a uniform sample, the
  random-input extension their completeness proof rests on. 0 (the report's algorithm)
  by default; the benchmark reports both.

Randomness (a ``numpy.random.Generator``) and the time budget are passed in; the clock is a
parameter too.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ntuhr_common.geometry import wrap_angle
from ntuhr_common.types import Pose2D

from .errors import (
    GoalOccupied,
    GoalOutsideMap,
    NoPathFound,
    PlanningTimeout,
    StartOccupied,
    StartOutsideMap,
)
from .grid import ConfigurationSpace
from .nf1 import GridGraph

_SQUARE3 = np.ones((3, 3), np.uint8)
NOMINAL_STEP_M = 0.06
# The report's control set {(2.0, 0), (1.4, +pi/6), (1.4, -pi/6)}, one unit = one nominal step.
DEFAULT_CONTROLS: tuple[tuple[float, float], ...] = (
    (2.0 * NOMINAL_STEP_M, 0.0),
    (1.4 * NOMINAL_STEP_M, math.pi / 6),
    (1.4 * NOMINAL_STEP_M, -math.pi / 6),
)

# The report's U plus turning in place by +-pi/6 (an option: ``RRTConfig(controls=WITH_TURN_IN_PLACE)``).
TURN_IN_PLACE: tuple[tuple[float, float], ...] = ((0.0, math.pi / 6), (0.0, -math.pi / 6))
WITH_TURN_IN_PLACE = DEFAULT_CONTROLS + TURN_IN_PLACE

Metric = Literal["nf", "l2"]
# NF1 makes goal-directed expansion safe, so the NF planner spends most iterations on it and
# keeps 10 % random exploration; L2 gets the textbook RRT bias (LaValle) -- each the best of
# {0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9} for its metric in the bug trap (docs/planning.md).
DEFAULT_GOAL_BIAS = {"nf": 0.9, "l2": 0.1}


@dataclass(frozen=True)
class RRTConfig:
    """Parameters of the RRT (validated on construction)."""

    metric: Metric = "nf"
    controls: tuple[tuple[float, float], ...] = DEFAULT_CONTROLS  # (arc length [m], heading change [rad])
    goal_bias: float | None = None  # probability of targeting the goal; None: 0.9 for nf, 0.1 for l2
    goal_tolerance_m: float = 0.10  # a node this close to the goal, with a free segment to it, ends the search
    heading_weight_m: float = 0.10  # [m/rad]: L2 = sqrt(dx^2 + dy^2 + (w * dyaw)^2)
    random_control_probability: float = 0.0  # completeness option (see module docstring)
    prune_revisits: bool = True
    revisit_cell_m: float = 0.03  # position bin for duplicate detection [m]
    heading_bins: int = 24  # heading bins for duplicate detection
    sweep_step_m: float | None = None  # collision-check spacing along a control [m]; None: r / 4 (1/3 cell if r = 0)
    max_nodes: int = 500_000
    connectivity: int = 4  # NF1 graph: 4 = Latombe's NF1 (unit steps, a breadth-first wave); 8 = octile Dijkstra
    nf_band: float = 3.0  # the NF1 wave first runs to this many times the octile distance; <= 0: whole grid
    nf_band_min_cells: int = 100_000  # grids with fewer free cells always get the whole wave
    check_every: int = 32  # iterations between clock checks

    def __post_init__(self) -> None:
        if self.metric not in ("nf", "l2"):
            raise ValueError(f"metric {self.metric!r} must be 'nf' or 'l2'")
        controls = tuple((float(a), float(b)) for a, b in self.controls)
        object.__setattr__(self, "controls", controls)
        if not 1 <= len(controls) <= 16:
            raise ValueError(f"the control set needs 1..16 controls, got {len(controls)}")
        for length, turn in controls:
            if not (math.isfinite(length) and length >= 0 and math.isfinite(turn) and abs(turn) < 2 * math.pi):
                raise ValueError(f"control ({length}, {turn}) needs a length >= 0 [m] and |turn| < 2 pi [rad]")
            if length == 0 and turn == 0:
                raise ValueError(f"control ({length}, {turn}) does not move: give it a length or a turn")
        if len(set(controls)) != len(controls):
            raise ValueError(f"the control set {controls} has duplicates")
        if self.goal_bias is None:
            object.__setattr__(self, "goal_bias", DEFAULT_GOAL_BIAS[self.metric])
        for name in ("goal_bias", "random_control_probability"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} {v} must lie in [0, 1]")
        for name in ("goal_tolerance_m", "heading_weight_m", "revisit_cell_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} {v} must be a positive number")
        if self.sweep_step_m is not None and not (math.isfinite(self.sweep_step_m) and self.sweep_step_m > 0):
            raise ValueError(f"sweep_step_m {self.sweep_step_m} must be positive")
        if not 1 <= self.heading_bins <= 64:
            raise ValueError(f"heading_bins {self.heading_bins} must lie in 1..64")
        if self.max_nodes < 2:
            raise ValueError(f"max_nodes {self.max_nodes} must be >= 2")
        if self.nf_band_min_cells < 0:
            raise ValueError(f"nf_band_min_cells {self.nf_band_min_cells} must be >= 0")
        if not math.isfinite(self.nf_band):
            raise ValueError(f"nf_band {self.nf_band} must be finite")
        if self.connectivity not in (4, 8):
            raise ValueError(f"connectivity {self.connectivity} must be 4 or 8")
        if self.check_every < 1:
            raise ValueError(f"check_every {self.check_every} must be >= 1")


@dataclass
class Tree:
    """The RRT as arrays: node i has pose (x[i], y[i], yaw[i]), parent[i] (-1 for the root) and
    the index control[i] of the control that created it."""

    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    parent: np.ndarray
    control: np.ndarray

    @property
    def size(self) -> int:
        return int(self.x.size)

    def edges(self) -> np.ndarray:
        """(size - 1, 2, 2) array of parent->child segments [m] (for plotting)."""
        child = np.flatnonzero(self.parent >= 0)
        par = self.parent[child]
        return np.stack(
            [np.stack([self.x[par], self.y[par]], axis=1), np.stack([self.x[child], self.y[child]], axis=1)], axis=1
        )


@dataclass
class PlanResult:
    """A plan: ``path`` (N, 3) poses [m, m, rad] from start to goal (the last is the goal pose)."""

    path: np.ndarray
    tree: Tree
    metric: str
    planning_time_s: float
    nf_time_s: float
    iterations: int
    path_length_m: float
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def tree_size(self) -> int:
        return self.tree.size

    def poses(self) -> list[Pose2D]:
        return [Pose2D(float(x), float(y), float(t)) for x, y, t in self.path]


def control_sweeps(controls: tuple[tuple[float, float], ...], step_m: float) -> np.ndarray:
    """Body-frame samples along each control arc: (nU, K, 3) array of (dx, dy, dyaw).

    Sample k = K - 1 is the arc's end; shorter arcs repeat their end sample.
    A control of length 0 is a turn in place (a humanoid can do it; the report's U has none).
    """
    counts = [max(1, math.ceil(length / step_m)) for length, _ in controls]
    k = max(counts)
    out = np.empty((len(controls), k, 3))
    for i, ((length, turn), n) in enumerate(zip(controls, counts, strict=True)):
        s = np.minimum(np.arange(1, k + 1), n) * (length / n)
        if length == 0:  # turn in place: the footprint (a circle) does not move
            out[i, :, 0], out[i, :, 1], out[i, :, 2] = 0.0, 0.0, turn
            continue
        kappa = turn / length
        if abs(kappa) < 1e-12:
            dx, dy = s, np.zeros_like(s)
        else:
            dx = np.sin(kappa * s) / kappa
            dy = (1.0 - np.cos(kappa * s)) / kappa
        out[i, :, 0], out[i, :, 1], out[i, :, 2] = dx, dy, kappa * s
    return out


class RRTPlanner:
    """RRT with discrete controls on one configuration space.

    The planner keeps the map's NF1 graph (built on first use with the NF metric), so that
    many plans on one map pay its construction once, like the C-space itself.
    """

    def __init__(self, cspace: ConfigurationSpace, config: RRTConfig | None = None) -> None:
        self.cspace = cspace
        self.config = config or RRTConfig()
        r = cspace.footprint_radius_m
        step = self.config.sweep_step_m or (r / 4.0 if r > 0 else cspace.resolution / 3.0)
        self.sweep_step_m = step
        self._sweeps = control_sweeps(self.config.controls, step)
        self._cls = np.ascontiguousarray(cspace.cell_class).tobytes()  # 0 safe, 1 blocked, 2 test exactly
        self._exact = cspace.point_checker()  # caches obstacle squares near MIXED cells across plans
        self._lengths = np.array([c[0] for c in self.config.controls])
        self._graph: GridGraph | None = None
        self._free_cells = np.flatnonzero(cspace.free.ravel())

    @property
    def graph(self) -> GridGraph:
        if self._graph is None:
            self._graph = GridGraph(self.cspace.free, connectivity=self.config.connectivity)
        return self._graph

    def _navigation_function(self, start: Pose2D, goal: Pose2D) -> np.ndarray:
        """NF1 [cells] toward the goal, for this query.

        * The wave stops once it has covered the start with a margin (navfn does the same):
          it first runs to ``nf_band`` times the octile distance, and grows by 4x until the
          start's value is finite (the whole grid at worst, which proves unreachability).
          Grids with fewer than ``nf_band_min_cells`` free cells get the whole wave at once.
          Cells beyond hold inf; the search treats them as far (see ``nf_at``).
        * It is extended by one cell around the free-centre cells: a collision-free point may
          lie in a cell whose centre is blocked (near an obstacle edge), and it gets its best
          neighbour's value plus one diagonal step.
        """
        import cv2  # imported with the C-space already; scipy.ndimage cost the first plan 0.4 s to import

        cs = self.cspace
        row, col = cs.omap.world_to_cell(goal.x, goal.y)
        srow, scol = cs.omap.world_to_cell(start.x, start.y)
        dr, dc = abs(srow - row), abs(scol - col)
        limit = self.config.nf_band * (max(dr, dc) + (math.sqrt(2.0) - 1) * min(dr, dc)) + 8.0
        if (self.config.nf_band <= 0 or self.graph.free_count < self.config.nf_band_min_cells
                or self.graph.connectivity == 4):
            limit = np.inf  # a small grid, or a breadth-first wave (it costs the same whatever its limit)
        full = math.sqrt(2.0) * self.graph.free_count + 1.0  # no shortest path is longer
        if cs.free[row, col]:
            seeds = [(row, col)]
        else:  # the goal point is free but its cell centre is not: seed from the free neighbours
            seeds = [(row + a, col + b) for a in (-1, 0, 1) for b in (-1, 0, 1)]
        while True:
            if limit >= full:
                limit = np.inf
            try:
                nf = self.graph.navigation_function_from(seeds, limit=limit)
            except ValueError:
                raise NoPathFound(
                    f"goal ({goal.x:.3f}, {goal.y:.3f}) lies in a gap narrower than the planning grid "
                    f"({cs.resolution} m): no free cell centre next to it"
                ) from None
            # the 3x3 minimum (an erosion), inf beyond the border
            near = cv2.erode(nf, _SQUARE3, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf) + math.sqrt(2.0)
            nf = np.where(np.isfinite(nf), nf, near)
            if math.isfinite(nf[srow, scol]) or limit == np.inf:
                return nf
            limit *= 4.0

    # ------------------------------------------------------------------ checks
    def check_endpoints(self, start: Pose2D, goal: Pose2D) -> None:
        """Raise StartOutsideMap / StartOccupied / GoalOutsideMap / GoalOccupied."""
        cs = self.cspace
        h, w = cs.shape
        r = cs.footprint_radius_m
        for pose, outside, occupied, name in (
            (start, StartOutsideMap, StartOccupied, "start"),
            (goal, GoalOutsideMap, GoalOccupied, "goal"),
        ):
            if not all(math.isfinite(v) for v in pose.as_tuple()):
                raise outside(f"{name} {pose.as_tuple()} is not finite")
            if not cs.omap.contains(pose.x, pose.y):
                raise outside(
                    f"{name} ({pose.x:.3f}, {pose.y:.3f}) lies outside the {w}x{h} map "
                    f"(x {cs.omap.origin_x:.2f}..{cs.omap.origin_x + w * cs.resolution:.2f}, "
                    f"y {cs.omap.origin_y:.2f}..{cs.omap.origin_y + h * cs.resolution:.2f} m)"
                )
            if not cs.point_free(pose.x, pose.y):
                row, col = cs.omap.world_to_cell(pose.x, pose.y)  # inside: checked above
                what = "an obstacle" if cs.raw_blocked[row, col] else f"less than the footprint radius {r} m from an obstacle"
                raise occupied(f"{name} ({pose.x:.3f}, {pose.y:.3f}) lies in {what} (cell {row}, {col})")

    # ------------------------------------------------------------------ plan
    def plan(
        self,
        start: Pose2D,
        goal: Pose2D,
        *,
        rng: np.random.Generator,
        time_limit_s: float,
        clock: Callable[[], float] = time.perf_counter,
        should_stop: Callable[[], bool] | None = None,
    ) -> PlanResult:
        """Grow a tree from ``start`` until a node reaches ``goal`` (within ``goal_tolerance_m``).

        BUILD_RRT (Table 1): each iteration draws a target (:meth:`TreeSearch.sample`), takes
        the nearest live node (:meth:`TreeSearch.nearest`), EXTENDs it (Table 2,
        :meth:`TreeSearch.extend`) and adds the chosen end (:meth:`TreeSearch.add`).

        Raises
        ------
        StartOutsideMap, StartOccupied, GoalOutsideMap, GoalOccupied
            Bad end points (checked before any work).
        NoPathFound
            The goal is unreachable in the C-space (NF metric), or every node is exhausted,
            or ``max_nodes`` was reached, or ``should_stop`` asked to stop.
        PlanningTimeout
            ``time_limit_s`` ran out. Both carry ``stats`` (iterations, tree size, the tree).
        """
        if not (math.isfinite(time_limit_s) and time_limit_s > 0):
            raise ValueError(f"time limit {time_limit_s} s must be a positive number")
        t0 = clock()
        deadline = t0 + time_limit_s
        self.check_endpoints(start, goal)
        cfg = self.config
        nf: np.ndarray | None = None
        nf_time = 0.0
        if cfg.metric == "nf":
            nf = self._navigation_function(start, goal) * self.cspace.resolution  # [m]
            nf_time = clock() - t0
            self._check_reachable(nf, start, goal, nf_time)
        search = TreeSearch(self, start, goal, nf)
        draws = search_draws(rng)
        p_goal = float(cfg.goal_bias)  # type: ignore[arg-type]
        p_rand = cfg.random_control_probability
        it = 0
        reached = 0 if search.at_goal(0) else -1  # the start itself may be at the goal
        stop_reason = ""
        while reached < 0:
            d_goal, d_rand, d_cell, d_jx, d_jy, d_yaw, d_pick = next(draws)
            it += 1
            if it % cfg.check_every == 0:
                if clock() > deadline:
                    raise PlanningTimeout(
                        f"no path within the time limit of {time_limit_s:g} s ({it} iterations, {search.n} nodes)",
                        stats=search.stats(it, nf_time),
                    )
                if should_stop is not None and should_stop():
                    raise NoPathFound("planning cancelled", stats=search.stats(it, nf_time))
            random_input = d_rand < p_rand
            to_goal = (not random_input) and d_goal < p_goal
            target = search.goal_pose if to_goal else search.sample(d_cell, d_jx, d_jy, d_yaw)
            near = search.nearest(target, to_goal)
            if near < 0:
                stop_reason = "every tree node is exhausted"
                break
            k, end = search.extend(near, target, to_goal, random_input, d_pick)
            if k >= 0:
                new = search.add(near, k, end)
                if search.at_goal(new):
                    reached = new
            if search.n >= cfg.max_nodes and reached < 0:
                stop_reason = f"the tree reached max_nodes = {cfg.max_nodes}"
                break
        if reached < 0:
            raise NoPathFound(f"no path: {stop_reason} ({it} iterations, {search.n} nodes)",
                              stats=search.stats(it, nf_time))
        path, length, controls = search.path_to(reached)
        return PlanResult(
            path=path,
            tree=search.tree(),
            metric=cfg.metric,
            planning_time_s=clock() - t0,
            nf_time_s=nf_time,
            iterations=it,
            path_length_m=length,
            stats={"controls": controls},
        )

    def _check_reachable(self, nf: np.ndarray, start: Pose2D, goal: Pose2D, nf_time_s: float) -> None:
        """Raise NoPathFound when the NF1 field of the goal does not reach the start."""
        cs = self.cspace
        srow, scol = cs.omap.world_to_cell(start.x, start.y)
        if not math.isfinite(nf[srow, scol]):
            raise NoPathFound(
                f"goal ({goal.x:.3f}, {goal.y:.3f}) is not reachable from start ({start.x:.3f}, {start.y:.3f}) "
                f"in the configuration space (footprint radius {cs.footprint_radius_m} m)",
                stats={"iterations": 0, "tree_size": 1, "nf_time_s": nf_time_s},
            )


#: one EXTEND result: the end pose (x [m], y [m], heading [rad]), its flat cell, its revisit key
#: and its NF1 value [m] when EXTEND scored it so (-1.0 when not: :meth:`TreeSearch.add` reads it)
_End = tuple[float, float, float, int, int, float]
_FAR_M = 1e9  # above every NF1 value [m]: points beyond the wave's band


def search_draws(rng: np.random.Generator) -> Iterator[list[float]]:
    """The search's random numbers, one row of seven per iteration: (goal, random input, cell,
    jitter x, jitter y, heading, pick), each uniform in [0, 1). Drawn from ``rng`` in batches
    (128 rows, doubling up to 4096: short plans draw little, long ones amortise the call), the
    same stream for the same seed."""
    batch = 128
    while True:
        yield from rng.random((batch, 7)).tolist()
        batch = min(2 * batch, 4096)


class TreeSearch:
    """One query's tree and the steps of BUILD_RRT / EXTEND on it (report, Tables 1 and 2).

    Node scalars live in Python lists (fast element access in the loops). The nearest-node
    search by L2 runs on one (capacity, 4) array of (x, y, w cos yaw, w sin yaw), where an
    exhausted node's row is +inf, so that it is never the nearest again with no mask to apply;
    with the NF metric, goal-directed nearest is a heap on NF1 (least first, newest among
    equals: depth first).
    """

    def __init__(self, planner: RRTPlanner, start: Pose2D, goal: Pose2D, nf: np.ndarray | None) -> None:
        cfg, cs = planner.config, planner.cspace
        self.cfg, self.cs = cfg, cs
        self.res = cs.resolution
        self.inv_res = 1.0 / cs.resolution
        self.h, self.w = cs.shape
        self.ox, self.oy = cs.omap.origin_x, cs.omap.origin_y
        self.gx, self.gy = goal.x, goal.y
        self.goal_pose = (goal.x, goal.y, float(wrap_angle(goal.yaw)))
        self.tol2 = cfg.goal_tolerance_m**2
        self.hwt = cfg.heading_weight_m
        self.cls = planner._cls
        self.exact = planner._exact
        self.free_cells = planner._free_cells
        # per control: the swept samples as Python tuples, and the end's heading change
        self.sweeps = [[(float(dx), float(dy)) for dx, dy, _ in sw] for sw in planner._sweeps]
        self.end_turn = [float(sw[-1, 2]) for sw in planner._sweeps]
        self.lengths = [c[0] for c in cfg.controls]
        self.full_mask = (1 << len(cfg.controls)) - 1
        self.inv_bin = 1.0 / cfg.revisit_cell_m
        self.inv_bin_a = cfg.heading_bins / (2 * math.pi)
        self.nf = nf
        self.nf_flat = memoryview(np.ascontiguousarray(nf).ravel()) if nf is not None else None
        # what the inner loops read, unpacked in one step per call
        self._grid = (self.ox, self.oy, self.inv_res, self.h, self.w, self.cls, self.exact)
        self._field = (self.nf_flat, self.ox, self.oy, self.inv_res, self.h, self.w, self.gx, self.gy)
        yaw0 = float(wrap_angle(start.yaw))
        # heading bins are centred on the start's heading
        self._bins = (yaw0, self.inv_bin_a, cfg.heading_bins, self.ox, self.oy, self.inv_bin)
        self.X: list[float] = [start.x]
        self.Y: list[float] = [start.y]
        self.T: list[float] = [yaw0]
        self.P: list[int] = [-1]
        self.U: list[int] = [-1]
        self.tried: list[int] = [0]  # bit k: control k was tried from the node (failed or used)
        self.dead: list[bool] = [False]
        self.A = np.full((1024, 4), np.inf)
        self.synced = 0  # rows of A filled from the lists: A is brought up to date when L2 needs it
        self.n = 1
        self.heap: list[tuple[float, int]] = []
        self.seen: set[int] = set()
        if cfg.prune_revisits:
            self.seen.add(self.state_key(start.x, start.y, yaw0))
        if nf is not None:
            heapq.heappush(self.heap, (self.nf_at(start.x, start.y, _flat_cell(start.x, start.y, self.ox, self.oy,
                                                                                self.res, self.w)), 0))

    # ---------------------------------------------------------------- measures
    def state_key(self, x: float, y: float, t: float) -> int:
        """The (x, y, heading) bin of a pose, for ``prune_revisits``."""
        a0, inv_bin_a, bins, ox, oy, inv_bin = self._bins
        b = math.floor((t - a0) * inv_bin_a + 0.5) % bins
        return ((math.floor((x - ox) * inv_bin) * 1_000_003) + math.floor((y - oy) * inv_bin)) * 64 + b

    def nf_at(self, x: float, y: float, cell: int) -> float:
        """NF1 [m] at a point: bilinear between the four nearest cell centres (a smooth field
        inside coarse cells), the cell's own value where a neighbour is inf."""
        nf, ox, oy, inv_res, h, w, gx, gy = self._field
        u = (x - ox) * inv_res - 0.5
        v = (y - oy) * inv_res - 0.5
        c0 = math.floor(u)
        r0 = math.floor(v)
        inf = math.inf
        if 0 <= r0 < h - 1 and 0 <= c0 < w - 1:
            i = r0 * w + c0
            a, b, c_, d = nf[i], nf[i + 1], nf[i + w], nf[i + w + 1]
            if a < inf and b < inf and c_ < inf and d < inf:
                fx, fy = u - c0, v - r0
                return float((a * (1 - fx) + b * fx) * (1 - fy) + (c_ * (1 - fx) + d * fx) * fy)
        val = float(nf[cell])
        if val < inf:
            return val
        # beyond the wave's band: far, ordered by the straight-line distance to the goal
        return _FAR_M + math.sqrt((x - gx) ** 2 + (y - gy) ** 2)

    def at_goal(self, i: int) -> bool:
        """Node ``i`` lies within the goal tolerance, with a free straight segment to the goal."""
        x, y = self.X[i], self.Y[i]
        return (x - self.gx) ** 2 + (y - self.gy) ** 2 <= self.tol2 and self.cs.segment_free((x, y), (self.gx, self.gy))

    # ---------------------------------------------------------------- BUILD_RRT
    def sample(self, d_cell: float, d_jx: float, d_jy: float, d_yaw: float) -> tuple[float, float, float]:
        """A uniform target in the free C-space: a free cell, a point in it, a heading."""
        n_free = self.free_cells.size
        r_, c_ = divmod(int(self.free_cells[min(int(d_cell * n_free), n_free - 1)]), self.w)
        return self.ox + (c_ + d_jx) * self.res, self.oy + (r_ + d_jy) * self.res, (d_yaw - 0.5) * 2 * math.pi

    def nearest(self, target: tuple[float, float, float], to_goal: bool) -> int:
        """The live node nearest ``target`` by DISTANCE: least NF1 toward the goal with the NF
        metric, else L2 (position only toward the goal, whose heading is free); -1 when every
        node is exhausted."""
        if to_goal and self.nf is not None:
            heap, dead = self.heap, self.dead
            while heap and dead[-heap[0][1]]:
                heapq.heappop(heap)
            return -heap[0][1] if heap else -1  # least NF1; among equals the newest (depth first)
        A, n = self._synced_rows(), self.n
        tx, ty, tt = target
        if to_goal:
            d2 = (A[:n, 0] - tx) ** 2 + (A[:n, 1] - ty) ** 2
        else:
            d2 = ((A[:n] - (tx, ty, self.hwt * math.cos(tt), self.hwt * math.sin(tt))) ** 2).sum(axis=1)
        near = int(d2.argmin())
        return -1 if d2[near] == np.inf else near

    def _synced_rows(self) -> np.ndarray:
        """A with every node's row, (x, y, w cos yaw, w sin yaw), +inf for exhausted nodes.
        With the NF metric most iterations need no L2 search: rows are filled in batches."""
        f, n, A = self.synced, self.n, self.A
        if f < n:
            if n > A.shape[0]:
                grown = np.full((max(2 * A.shape[0], n), 4), np.inf)
                grown[:f] = A[:f]
                self.A = A = grown
            hwt, T = self.hwt, self.T
            if n - f == 1:  # the common case with L2: one new node since the last search
                t = T[f]
                A[f] = (self.X[f], self.Y[f], hwt * math.cos(t), hwt * math.sin(t)) if not self.dead[f] else np.inf
                self.synced = n
                return A
            A[f:n, 0] = self.X[f:n]
            A[f:n, 1] = self.Y[f:n]
            A[f:n, 2] = [hwt * math.cos(t) for t in T[f:n]]
            A[f:n, 3] = [hwt * math.sin(t) for t in T[f:n]]
            dead = np.flatnonzero(self.dead[f:n])
            if dead.size:
                A[f + dead] = np.inf
            self.synced = n
        return A

    # ---------------------------------------------------------------- EXTEND
    def extend(self, near: int, target: tuple[float, float, float], to_goal: bool, random_input: bool,
               d_pick: float) -> tuple[int, _End]:
        """EXTEND node ``near`` toward ``target`` with every untried control: (control, end)
        of the end kept (nearest the target; with ``random_input`` a uniformly chosen valid
        one, by ``d_pick``), control -1 when none is valid. Every control that fails or leads
        to a state the tree has is marked tried; so is the one kept, and a node with every
        control tried is exhausted."""
        mask = self.tried[near]
        x0, y0, th0 = self.X[near], self.Y[near], self.T[near]
        c, s = math.cos(th0), math.sin(th0)
        tx, ty, tt = target
        use_nf = to_goal and self.nf is not None
        hw2 = self.hwt**2
        two_pi = 2 * math.pi
        prune, seen, end_turn, nf_at = self.cfg.prune_revisits, self.seen, self.end_turn, self.nf_at
        ox, oy, inv_res, h, w, cls, exact = self._grid
        floor = math.floor
        best_k = -1
        best_score = math.inf
        best: _End = (0.0, 0.0, 0.0, 0, 0, -1.0)
        valid: list[tuple[int, _End]] = []
        for k, samples in enumerate(self.sweeps):
            if (mask >> k) & 1:
                continue
            # the footprint swept along the arc: every sample free and inside the map
            px = py = 0.0
            col = row = 0
            hit = False
            for dx, dy in samples:
                px = x0 + c * dx - s * dy
                py = y0 + s * dx + c * dy
                col = floor((px - ox) * inv_res)
                row = floor((py - oy) * inv_res)
                if row < 0 or row >= h or col < 0 or col >= w:
                    hit = True
                    break
                cl = cls[row * w + col]
                if cl and (cl == 1 or not exact(px, py)):
                    hit = True
                    break
            if hit:
                mask |= 1 << k  # memoised failure
                continue
            cell = row * w + col
            et = (th0 + end_turn[k] + math.pi) % two_pi - math.pi
            key = 0
            if prune:
                key = self.state_key(px, py, et)
                if key in seen:
                    mask |= 1 << k  # leads to a state the tree already has
                    continue
            if random_input:
                valid.append((k, (px, py, et, cell, key, -1.0)))
                continue
            if use_nf:
                score = nf_at(px, py, cell)
            else:
                score = (px - tx) ** 2 + (py - ty) ** 2
                if not to_goal:
                    score += hw2 * (2.0 - 2.0 * math.cos(et - tt))  # chord of the heading difference
            if score < best_score:
                best_score, best_k, best = score, k, (px, py, et, cell, key, score if use_nf else -1.0)
        if valid:  # random-input extension: a uniformly chosen valid control
            best_k, best = valid[min(int(d_pick * len(valid)), len(valid) - 1)]
        if best_k >= 0:
            mask |= 1 << best_k
        self.tried[near] = mask
        if mask == self.full_mask:
            self.dead[near] = True
            if near < self.synced:
                self.A[near] = np.inf
        return best_k, best

    def add(self, parent: int, k: int, end: _End) -> int:
        """Append the node ``end`` reached from ``parent`` by control ``k``; returns its index."""
        ex, ey, et, cell, key, nf_value = end
        n = self.n
        self.X.append(ex)
        self.Y.append(ey)
        self.T.append(et)
        self.P.append(parent)
        self.U.append(k)
        self.tried.append(0)
        self.dead.append(False)
        if self.cfg.prune_revisits:
            self.seen.add(key)
        if self.nf is not None:
            heapq.heappush(self.heap, (nf_value if nf_value >= 0.0 else self.nf_at(ex, ey, cell), -n))
        self.n = n + 1
        return n

    # ---------------------------------------------------------------- results
    def tree(self) -> Tree:
        return Tree(np.array(self.X), np.array(self.Y), np.array(self.T), np.array(self.P, dtype=np.int64),
                    np.array(self.U, dtype=np.int8))

    def stats(self, iterations: int, nf_time_s: float) -> dict[str, Any]:
        """What a failed search reports (``PlanningError.stats``)."""
        return {"iterations": iterations, "tree_size": self.n, "nf_time_s": nf_time_s, "tree": self.tree()}

    def path_to(self, reached: int) -> tuple[np.ndarray, float, list[int]]:
        """Root -> ``reached``, then the goal pose: the (N, 3) path, its length [m] (arcs plus
        the straight tail to the goal) and the controls along it."""
        chain = []
        i = reached
        while i >= 0:
            chain.append(i)
            i = self.P[i]
        chain.reverse()
        path = np.array([[self.X[i], self.Y[i], self.T[i]] for i in chain] + [list(self.goal_pose)])
        tail = math.hypot(self.gx - self.X[reached], self.gy - self.Y[reached])
        controls = [self.U[i] for i in chain[1:]]
        return path, float(sum(self.lengths[u] for u in controls) + tail), controls


def _flat_cell(x: float, y: float, ox: float, oy: float, res: float, w: int) -> int:
    return int(math.floor((y - oy) / res)) * w + int(math.floor((x - ox) / res))
