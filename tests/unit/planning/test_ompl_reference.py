"""The OMPL reference planners solve our problems under our collision model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.types import OccupancyMap, Pose2D
from ntuhr_planning.grid import ConfigurationSpace
from ntuhr_planning.rrt import DEFAULT_CONTROLS

pytestmark = pytest.mark.unit
import ompl  # noqa: E402,F401  (a hard dependency: a missing one must fail, not skip)

from ntuhr_planning.ompl_reference import PLANNERS, plan_ompl, seed_ompl  # noqa: E402


@pytest.fixture(scope="module")
def problem() -> tuple[ConfigurationSpace, Pose2D, Pose2D]:
    seed_ompl(7)
    data = np.zeros((40, 60), dtype=np.int8)
    data[0:30, 28:32] = 100  # a wall with a gap at the top
    return ConfigurationSpace(OccupancyMap(data, 0.05)), Pose2D(0.5, 0.5, 0.0), Pose2D(2.5, 0.5, math.pi)


@pytest.mark.parametrize("name", PLANNERS)
def test_ompl_planner_solves_with_our_collision_model(problem, name: str) -> None:
    cs, start, goal = problem
    r = plan_ompl(cs, start, goal, name, time_limit_s=20.0, goal_tolerance_m=0.1, controls=DEFAULT_CONTROLS)
    assert r.success and r.tree_size >= 2 and r.path.shape[1] == 3
    assert r.path[0, :2] == pytest.approx([start.x, start.y])
    assert math.hypot(*(r.path[-1, :2] - [goal.x, goal.y])) <= 0.1 + 1e-9
    # every state valid, and the path goes round the wall (above y = 1.5 m)
    assert cs.points_free(r.path[:, :2]).all()
    assert r.path[:, 1].max() > 1.5 - 0.12
    if name != "cRRT":  # straight segments between states are valid too
        for a, b in zip(r.path[:-1, :2], r.path[1:, :2], strict=True):
            assert cs.segment_free(tuple(a), tuple(b))
    assert r.path_length_m >= 2.0


def test_unknown_planner(problem) -> None:
    cs, start, goal = problem
    with pytest.raises(ValueError, match="OMPL planner 'PRM' is not one of"):
        plan_ompl(cs, start, goal, "PRM", time_limit_s=1.0)
