"""Planning and walking agree: every plan the planner node would publish passes the walking
controller's own feasibility check (reach, turn, no crossing, side steps led by the foot on
the side of travel, soles apart), from the stance the robot stands in at the start."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.types import Footstep, OccupancyMap, Pose2D
from ntuhr_description.gait import check_footsteps
from ntuhr_planning.planner import FootstepPlanner

pytestmark = pytest.mark.unit


def _node_config():
    from ntuhr_planning.planner_node import PARAMETERS, config_from

    return config_from({k: v[0] for k, v in PARAMETERS.items()})


def _stance(p: Pose2D, half: float = 0.04) -> dict[str, Footstep]:
    nx, ny = -math.sin(p.yaw), math.cos(p.yaw)
    return {
        "left": Footstep("left", p.x + half * nx, p.y + half * ny, p.yaw),
        "right": Footstep("right", p.x - half * nx, p.y - half * ny, p.yaw),
    }


def _world(rng: np.random.Generator) -> OccupancyMap:
    data = np.zeros((80, 80), np.int8)  # 4 m x 4 m
    for _ in range(4):
        r, c = rng.integers(10, 70, 2)
        data[r : r + rng.integers(3, 10), c : c + rng.integers(3, 10)] = 100
    return OccupancyMap(data, 0.05)


@pytest.mark.parametrize("seed", range(12))
def test_planned_footsteps_are_walkable(seed):
    """Three queries per world, start and goal drawn in the same connected part of the free
    space (so each has a plan: a PlanningError fails the test), every plan checked."""
    from scipy import ndimage

    config = _node_config()
    rng = np.random.default_rng(seed)
    omap = _world(rng)
    planner = FootstepPlanner(omap, config)
    labels, n = ndimage.label(planner.cspace.free)  # 4-connected, as the planner's NF1 wave
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    cells = np.argwhere(labels == 1 + int(np.argmax(sizes)))  # the largest part
    for _ in range(3):
        (r0, c0), (r1, c1) = cells[rng.choice(len(cells), 2, replace=False)]
        start = Pose2D(*omap.cell_to_world(r0, c0), float(rng.uniform(-math.pi, math.pi)))
        goal = Pose2D(*omap.cell_to_world(r1, c1), float(rng.uniform(-math.pi, math.pi)))
        # a generous time limit: the outcome is the planner's, not the loaded test machine's
        plan = planner.plan(start, goal, rng=rng, time_limit_s=60.0)
        check_footsteps(_stance(start), plan.footsteps)
        a, b = plan.footsteps[-2:]
        assert ((a.x + b.x) / 2, (a.y + b.y) / 2) == pytest.approx((goal.x, goal.y), abs=1e-6)


def test_a_goal_beside_the_robot_is_reached_by_side_steps():
    config = _node_config()
    omap = OccupancyMap(np.zeros((60, 60), np.int8), 0.05)
    planner = FootstepPlanner(omap, config)
    start, goal = Pose2D(1.5, 1.5, 0.0), Pose2D(1.55, 1.42, 0.0)  # 8 cm to the right, 5 cm ahead
    plan = planner.plan(start, goal, rng=np.random.default_rng(0), time_limit_s=5.0)
    check_footsteps(_stance(start), plan.footsteps)


@pytest.mark.parametrize("goal", [Pose2D(-1.0, 0.0, 0.0), Pose2D(0.0, 0.0, math.pi), Pose2D(1.0, 0.3, 0.0)])
def test_the_walker_takes_the_plan_where_it_was_planned(goal):
    """/footsteps (the node's form: led by the stance pair) walked by the controller's own
    re-anchoring lands where the planner put it. Without the stance pair, the first steps of
    a turn in place (millimetres and up to 0.35 rad from the feet) passed for the stance and
    the whole plan was turned by their heading: a walk back to the start ended 0.26 m aside."""
    from ntuhr_description.walking import WalkingConfig, reanchor
    from ntuhr_planning.footsteps import with_stance_pair

    config = _node_config()
    planner = FootstepPlanner(OccupancyMap(np.zeros((120, 120), np.int8), 0.05, -3.0, -3.0), config)
    start = Pose2D(0.0, 0.0, 0.0)
    plan = planner.plan(start, goal, rng=np.random.default_rng(0), time_limit_s=5.0)
    sent = with_stance_pair(plan.footsteps, (start.x, start.y, start.yaw), config.footsteps)
    walking = WalkingConfig()
    steps, offset = reanchor(sent, _stance(start), tolerance_m=walking.anchor_tolerance_m,
                             tolerance_rad=walking.anchor_tolerance_rad, limits=walking.limits)
    assert offset is not None and np.abs(offset).max() < 1e-9
    assert len(steps) == len(plan.footsteps)
    for got, want in zip(steps, plan.footsteps, strict=True):
        assert got.side == want.side
        assert (got.x, got.y, got.yaw) == pytest.approx((want.x, want.y, want.yaw), abs=1e-9)
