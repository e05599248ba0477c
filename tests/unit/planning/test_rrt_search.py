"""The parts of the RRT's search (``TreeSearch``, ``search_draws``), each on a case with a known answer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.types import OccupancyMap, Pose2D
from ntuhr_planning.grid import ConfigurationSpace
from ntuhr_planning.rrt import WITH_TURN_IN_PLACE, RRTConfig, RRTPlanner, TreeSearch, search_draws

pytestmark = pytest.mark.unit


def room(wall_col: int | None = None) -> ConfigurationSpace:
    """A 2 m x 2 m room at 0.05 m (a wall at ``wall_col`` from top to bottom when given)."""
    data = np.zeros((40, 40), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    if wall_col is not None:
        data[:, wall_col] = 100
    return ConfigurationSpace(OccupancyMap(data=data, resolution=0.05))


def test_draws_are_the_generator_stream_in_growing_batches() -> None:
    draws = search_draws(np.random.default_rng(4))
    rows = [next(draws) for _ in range(128 + 256 + 1)]
    ref = np.random.default_rng(4)
    expected = np.concatenate([ref.random((128, 7)), ref.random((256, 7)), ref.random((512, 7))[:1]])
    assert np.array_equal(np.array(rows), expected)


def test_extend_keeps_the_control_nearest_the_target_and_marks_it_tried() -> None:
    search = TreeSearch(RRTPlanner(room(), RRTConfig(metric="l2")), Pose2D(1.0, 1.0, 0.0), Pose2D(1.7, 1.0, 0.0), None)
    k, end = search.extend(0, (1.7, 1.0, 0.0), True, False, 0.0)
    assert k == 0  # the straight stride: 0.12 m toward the goal
    assert end[:3] == pytest.approx((1.12, 1.0, 0.0))
    assert search.tried[0] == 0b001
    new = search.add(0, k, end)
    assert (new, search.n, search.P[new], search.U[new]) == (1, 2, 0, 0)
    # its successor is nearer the goal than the root
    assert search.nearest((1.7, 1.0, 0.0), True) == 1


def test_a_node_with_every_control_blocked_is_exhausted_and_never_nearest() -> None:
    # a wall 0.15 m ahead: the stride and both arcs bring the footprint into it; no turn in place
    planner = RRTPlanner(room(wall_col=25), RRTConfig(metric="l2", controls=WITH_TURN_IN_PLACE[:3]))
    search = TreeSearch(planner, Pose2D(1.1, 1.0, 0.0), Pose2D(0.5, 1.0, 0.0), None)
    k, _ = search.extend(0, (0.5, 1.0, 0.0), True, False, 0.0)
    assert k == -1
    assert search.tried[0] == search.full_mask
    assert search.dead[0]
    assert search.nearest((0.5, 1.0, 0.0), True) == -1


def test_turn_in_place_is_valid_where_every_arc_is_blocked() -> None:
    planner = RRTPlanner(room(wall_col=25), RRTConfig(metric="l2", controls=WITH_TURN_IN_PLACE))
    search = TreeSearch(planner, Pose2D(1.1, 1.0, 0.0), Pose2D(0.5, 1.0, 0.0), None)
    k, end = search.extend(0, (0.5, 1.0, math.pi), False, False, 0.0)
    assert k in (3, 4)  # a turn in place; the position stays
    assert end[:2] == pytest.approx((1.1, 1.0))


def test_nf_at_is_bilinear_between_cell_centres() -> None:
    cs = room()
    nf = np.zeros(cs.shape)
    nf[:, :] = np.arange(cs.shape[1]) * 0.05  # NF1 [m] grows with the column
    search = TreeSearch(RRTPlanner(cs), Pose2D(1.0, 1.0, 0.0), Pose2D(0.5, 1.0, 0.0), nf)
    x = 0.05 * 10.5 + 0.02  # 0.4 of the way from column 10's centre to column 11's
    assert search.nf_at(x, 1.0, 20 * 40 + 10) == pytest.approx(0.05 * 10.4)


def test_path_to_runs_from_the_root_to_the_goal_pose() -> None:
    search = TreeSearch(RRTPlanner(room(), RRTConfig(metric="l2")), Pose2D(1.0, 1.0, 0.0), Pose2D(1.2, 1.0, 0.0), None)
    k, end = search.extend(0, (1.2, 1.0, 0.0), True, False, 0.0)
    new = search.add(0, k, end)
    assert search.at_goal(new)
    path, length, controls = search.path_to(new)
    assert np.allclose(path, [[1.0, 1.0, 0.0], [1.12, 1.0, 0.0], [1.2, 1.0, 0.0]])
    assert length == pytest.approx(0.2)
    assert controls == [0]
