"""The pipeline: C-space + RRT + footsteps, and its config checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_bringup.datatypes import OccupancyMap, Pose2D
from ntuhr_planning.errors import FootstepError
from ntuhr_planning.footsteps import FootstepLimits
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
