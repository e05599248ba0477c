"""The pipeline: C-space + RRT + footsteps, and its config checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.types import OccupancyMap, Pose2D
from ntuhr_description.feet import FootstepLimits
from ntuhr_planning.errors import FootstepError
from ntuhr_planning.planner import FootstepPlanner, PlannerConfig, heading_along_nf

pytestmark = pytest.mark.unit


def test_plan_gives_path_and_footsteps() -> None:
    data = np.zeros((40, 60), dtype=np.int8)
    data[0:30, 28:32] = 100
    planner = FootstepPlanner(OccupancyMap(data, 0.05))
    plan = planner.plan(Pose2D(0.5, 0.5, 0.0), Pose2D(2.5, 0.5, 0.0), rng=np.random.default_rng(0), time_limit_s=30)
    assert plan.path[0] == pytest.approx([0.5, 0.5, 0.0])
    assert len(plan.footsteps) >= 2 and plan.footsteps[-1].x == pytest.approx(2.5, abs=0.05)


def test_heading_along_nf_points_down_the_corridor() -> None:
    data = np.full((40, 40), 100, dtype=np.int8)
    data[5:35, 15:25] = 0  # a vertical corridor
    data[5:15, 15:38] = 0  # turning right at the bottom
    planner = FootstepPlanner(OccupancyMap(data, 0.05))
    yaw = heading_along_nf(planner, (1.0, 1.6), (1.7, 0.5))
    assert yaw == pytest.approx(-math.pi / 2, abs=0.5)  # down first, not straight at the goal
    # unreachable or blocked: the straight line
    assert heading_along_nf(planner, (0.1, 0.1), (1.0, 1.0)) == pytest.approx(math.atan2(0.9, 0.9))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"footprint_radius_m": -0.1}, "footprint radius -0.1 m must be finite and >= 0"),
        ({"footprint_radius_m": 0.05}, r"smaller than the soles' reach 0\.086 m"),
        ({"footprint_radius_m": 0.15, "footsteps": FootstepLimits(foot_separation_m=0.3)}, r"soles. reach 0\.187 m"),
    ],
)
def test_bad_config(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PlannerConfig(**kwargs)


def test_zero_footprint_plans_but_checks_every_sole() -> None:
    data = np.zeros((40, 60), dtype=np.int8)
    data[18:22, :] = 100  # a wall with no gap: a point robot cannot cross either
    data[18:22, 28:31] = 0  # a 0.15 m gap: the point robot fits, its feet do not
    planner = FootstepPlanner(OccupancyMap(data, 0.05), PlannerConfig(footprint_radius_m=0.0))
    with pytest.raises(FootstepError, match=r"footstep \d+ of \d+ \((left|right) sole at .* overlaps an obstacle"):
        planner.plan(Pose2D(1.45, 0.5, math.pi / 2), Pose2D(1.45, 1.5, math.pi / 2), rng=np.random.default_rng(0),
                     time_limit_s=30)


def _open_room(n: int = 60) -> OccupancyMap:
    return OccupancyMap(np.zeros((n, n), np.int8), 0.05)  # 3 m x 3 m, all free


def test_remaining_path_free_looks_only_ahead_of_the_robot() -> None:
    from ntuhr_planning.grid import ConfigurationSpace
    from ntuhr_planning.planner import remaining_path_free

    path = np.array([[0.5 + 0.1 * i, 1.5, 0.0] for i in range(20)])  # x 0.5 .. 2.4 along y = 1.5
    data = np.zeros((60, 60), np.int8)
    data[28:33, 14:16] = 100  # a new obstacle on the path near x = 0.75 (behind the robot below)
    cs = ConfigurationSpace(OccupancyMap(data, 0.05), footprint_radius_m=0.12)
    assert not remaining_path_free(cs, path, (0.5, 1.5))  # the obstacle is ahead
    assert remaining_path_free(cs, path, (1.2, 1.5))  # the robot has passed it
    data2 = data.copy()
    data2[28:33, 40:42] = 100  # ahead again, between samples of the sparse path: dense check finds it
    cs2 = ConfigurationSpace(OccupancyMap(data2, 0.05), footprint_radius_m=0.12)
    assert not remaining_path_free(cs2, path, (1.2, 1.5))
    with pytest.raises(ValueError, match=r"path must be an \(N, 2\+\) array"):
        remaining_path_free(cs, np.zeros((0, 3)), (0.0, 0.0))


def test_with_disc_free_clears_only_around_the_robot() -> None:
    from ntuhr_planning.planner import with_disc_free

    data = np.full((60, 60), 100, np.int8)
    m = with_disc_free(OccupancyMap(data, 0.05), 1.5, 1.5, 0.12)
    rows, cols = np.nonzero(m.data == 0)
    xs, ys = (cols + 0.5) * 0.05, (rows + 0.5) * 0.05
    assert len(rows) > 0 and np.all(np.hypot(xs - 1.5, ys - 1.5) <= 0.12 + 0.05)
    assert m.data[m.world_to_cell(1.5, 1.5)] == 0 and m.data[m.world_to_cell(1.5, 1.8)] == 100
    assert data.min() == 100  # the input is not modified
    edge = with_disc_free(OccupancyMap(data, 0.05), 0.0, 0.0, 0.12)  # at the map's corner: no index error
    assert edge.data[0, 0] == 0


def test_a_goal_beside_a_stray_obstacle_cell_is_moved_to_the_nearest_free_point() -> None:
    """A sensed map's stray cell 0.1 m from the goal blocks it (footprint 0.12 m): with a goal
    search radius the plan ends at the nearest free point, without one the goal is refused."""
    from ntuhr_planning.errors import GoalOccupied

    data = np.zeros((40, 60), dtype=np.int8)
    data[20, 51] = 100  # one cell, its centre 0.075 m from the goal (2.5, 1.0)
    omap = OccupancyMap(data, 0.05)
    goal = Pose2D(2.5, 1.0, 0.0)
    with pytest.raises(GoalOccupied, match="footprint radius"):
        FootstepPlanner(omap).plan(Pose2D(0.5, 1.0, 0.0), goal, rng=np.random.default_rng(0), time_limit_s=10)
    planner = FootstepPlanner(omap, PlannerConfig(goal_search_radius_m=0.1))
    plan = planner.plan(Pose2D(0.5, 1.0, 0.0), goal, rng=np.random.default_rng(0), time_limit_s=10)
    assert 0 < plan.goal_moved_m <= 0.1
    assert planner.cspace.point_free(plan.goal.x, plan.goal.y)
    a, b = plan.footsteps[-2:]
    assert math.hypot((a.x + b.x) / 2 - plan.goal.x, (a.y + b.y) / 2 - plan.goal.y) < 1e-6
    # a free goal is not moved; a goal deep in an obstacle is still refused
    assert planner.free_goal_near(Pose2D(1.5, 1.0, 0.3)) == Pose2D(1.5, 1.0, 0.3)
    data[10:30, 40:58] = 100
    walled = FootstepPlanner(OccupancyMap(data, 0.05), PlannerConfig(goal_search_radius_m=0.1))
    with pytest.raises(GoalOccupied):
        walled.plan(Pose2D(0.5, 1.0, 0.0), Pose2D(2.45, 1.0, 0.0), rng=np.random.default_rng(0), time_limit_s=10)
