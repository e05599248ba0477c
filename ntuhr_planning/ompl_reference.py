"""OMPL reference planners on the same problems as :mod:`ntuhr_planning.rrt`.

Same configuration space (the inflated grid, so the same circular footprint), same start,
goal and positional goal tolerance, same time limit:

* ``"RRT"`` and ``"RRTConnect"``: OMPL's geometric planners in SE2 (straight-line
  interpolation, motions checked every third of a cell);
* ``"cRRT"``: OMPL's kinodynamic ``oc.RRT`` with the *same* discrete controls, each arc
  swept in sub-steps by the propagator. OMPL 2.0.1's Python bindings cannot subclass a
  control sampler, so its EXTEND applies one random control rather than trying all of them
  (see ../shared/notes/ompl-opencv.md).

The SO2 part of SE2 gets weight 0 so that "within the goal tolerance" means a position
within ``goal_tolerance_m``, as for our RRT (the footprint is a circle, so heading does not
change validity). OMPL's RNG can only be seeded once per process, before any space exists:
:func:`seed_ompl`. ``ompl`` is imported lazily; without it :func:`ompl_available` is False.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ntuhr_common.geometry import wrap_angle
from ntuhr_common.types import Pose2D

from .grid import ConfigurationSpace
from .rrt import DEFAULT_CONTROLS, control_sweeps

PLANNERS = ("RRT", "RRTConnect", "cRRT")
_seeded = False


def ompl_available() -> bool:
    try:
        import ompl  # noqa: F401
    except ImportError:
        return False
    return True


def seed_ompl(seed: int) -> bool:
    """Seed OMPL's global RNG; only effective before the first OMPL space exists (returns False after)."""
    global _seeded
    from ompl import util as ou

    if _seeded:
        return False
    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(int(seed))
    _seeded = True
    return True


@dataclass
class OmplResult:
    planner: str
    success: bool
    planning_time_s: float
    tree_size: int
    path_length_m: float
    path: np.ndarray  # (N, 3) [m, m, rad]; empty when no exact solution


def _validity(cspace: ConfigurationSpace):
    """The exact footprint test of our planner, as the scalar callable OMPL calls per state."""
    return cspace.point_checker()


def _se2(cspace: ConfigurationSpace):
    from ompl import base as ob

    _quiet()
    space = ob.SE2StateSpace()
    bounds = ob.RealVectorBounds(2)
    om = cspace.omap
    bounds.setLow(0, om.origin_x)
    bounds.setHigh(0, om.origin_x + om.width * om.resolution)
    bounds.setLow(1, om.origin_y)
    bounds.setHigh(1, om.origin_y + om.height * om.resolution)
    space.setBounds(bounds)
    space.setSubspaceWeight(1, 0.0)
    return space


def _quiet() -> None:
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)


def _solve(ss, time_limit_s: float, t0: float):
    """Run a SimpleSetup's planner: (elapsed [s] since t0, exact?, (N, 3) x/y/yaw path, OMPL path)."""
    ss.solve(float(time_limit_s))
    elapsed = time.perf_counter() - t0
    if not ss.haveExactSolutionPath():
        return elapsed, False, np.empty((0, 3)), None
    p = ss.getSolutionPath()
    states = [p.getState(i) for i in range(p.getStateCount())]
    return elapsed, True, np.array([[st.getX(), st.getY(), st.getYaw()] for st in states]), p


def _state(space, pose: Pose2D):
    s = space.allocState()
    s.setX(float(pose.x))
    s.setY(float(pose.y))
    s.setYaw(wrap_angle(float(pose.yaw)))  # SO2 bounds are [-pi, pi)
    return s


def plan_ompl(
    cspace: ConfigurationSpace,
    start: Pose2D,
    goal: Pose2D,
    planner: str,
    *,
    time_limit_s: float,
    goal_tolerance_m: float = 0.10,
    controls: tuple[tuple[float, float], ...] = DEFAULT_CONTROLS,
    checker=None,
) -> OmplResult:
    """Solve one problem with an OMPL planner; time measured around the per-query setup
    (space, SimpleSetup, planner) and solve, as our RRT's time covers its per-query NF1 wave
    and tree.

    ``checker``: a ``cspace.point_checker()`` kept across queries on one map, as our
    :class:`~ntuhr_planning.rrt.RRTPlanner` keeps its own (its cache of obstacle squares
    warm); None builds a fresh one, outside the clock, whose cache then fills inside it."""
    if planner not in PLANNERS:
        raise ValueError(f"OMPL planner {planner!r} is not one of {PLANNERS}")
    from ompl import base as ob
    from ompl import control as oc
    from ompl import geometric as og

    free_xy = checker if checker is not None else _validity(cspace)
    t0 = time.perf_counter()
    space = _se2(cspace)
    extent = space.getMaximumExtent()
    if planner in ("RRT", "RRTConnect"):
        ss = og.SimpleSetup(space)
        ss.setStateValidityChecker(lambda s: free_xy(s.getX(), s.getY()))
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(cspace.resolution / 3.0 / extent)
        ss.setStartAndGoalStates(_state(space, start), _state(space, goal), goal_tolerance_m)
        ss.setPlanner(og.RRT(si) if planner == "RRT" else og.RRTConnect(si))
        elapsed, ok, path, p = _solve(ss, time_limit_s, t0)
        length = float(np.hypot(*np.diff(path[:, :2], axis=0).T).sum()) if ok else math.nan
    else:
        sweeps = control_sweeps(tuple(controls), cspace.resolution / 3.0)
        cspace_u = oc.RealVectorControlSpace(space, 1)
        cb = ob.RealVectorBounds(1)
        cb.setLow(0.0)
        cb.setHigh(len(controls) - 1e-6)  # the integer part indexes the primitive
        cspace_u.setBounds(cb)
        ss = oc.SimpleSetup(cspace_u)
        ss.setStateValidityChecker(lambda s: free_xy(s.getX(), s.getY()))
        sw = [s.tolist() for s in sweeps]

        def propagate(state, control, duration, result) -> None:
            k = min(int(control[0]), len(sw) - 1)
            x, y, t = state.getX(), state.getY(), state.getYaw()
            c, s = math.cos(t), math.sin(t)
            for dx, dy, dt in sw[k]:
                px, py = x + c * dx - s * dy, y + s * dx + c * dy
                result.setX(px)
                result.setY(py)
                result.setYaw(wrap_angle(t + dt))
                if not free_xy(px, py):
                    return  # the colliding point: the validity check rejects the motion

        ss.setStatePropagator(propagate)
        si = ss.getSpaceInformation()
        si.setPropagationStepSize(1.0)
        si.setMinMaxControlDuration(1, 1)
        ss.setStartAndGoalStates(_state(space, start), _state(space, goal), goal_tolerance_m)
        ss.setPlanner(oc.RRT(si))
        elapsed, ok, path, p = _solve(ss, time_limit_s, t0)
        length = (float(sum(controls[min(int(p.getControl(i)[0]), len(controls) - 1)][0]
                            for i in range(p.getControlCount()))) if ok else math.nan)
    pd = ob.PlannerData(si)
    ss.getPlannerData(pd)
    return OmplResult(planner, ok, elapsed, int(pd.numVertices()), length, path)
