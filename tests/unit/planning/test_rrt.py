"""RRT with discrete controls: paths valid, memo and exhaustion, determinism, every bad input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from ntuhr_common.geometry import wrap_angle
from ntuhr_common.types import OccupancyMap, Pose2D
from ntuhr_planning.errors import (
    GoalOccupied,
    GoalOutsideMap,
    NoPathFound,
    PlanningError,
    PlanningTimeout,
    StartOccupied,
    StartOutsideMap,
)
from ntuhr_planning.grid import ConfigurationSpace
from ntuhr_planning.rrt import DEFAULT_CONTROLS, RRTConfig, RRTPlanner, control_sweeps
from ntuhr_planning.synthetic import bug_trap

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def trap() -> tuple[ConfigurationSpace, Pose2D, Pose2D]:
    omap, start, goal = bug_trap(size_m=4.0, cavity_m=1.5, opening_m=0.6)
    return ConfigurationSpace(omap), start, goal


def apply(pose: np.ndarray, control: int, controls=DEFAULT_CONTROLS, step: float = 0.001) -> np.ndarray:
    """Ground truth: the pose after a control, and the arc's samples (N, 2)."""
    sw = control_sweeps((controls[control],), step)[0]
    x, y, t = pose
    c, s = math.cos(t), math.sin(t)
    pts = np.stack([x + c * sw[:, 0] - s * sw[:, 1], y + s * sw[:, 0] + c * sw[:, 1]], axis=1)
    return np.array([pts[-1, 0], pts[-1, 1], wrap_angle(t + sw[-1, 2])]), pts


def shrunk(cs: ConfigurationSpace) -> ConfigurationSpace:
    return ConfigurationSpace(cs.omap, footprint_radius_m=cs.footprint_radius_m * (1 - 1 / 128) - 1e-9)


def check_plan(result, cs: ConfigurationSpace, start: Pose2D, goal: Pose2D, cfg: RRTConfig) -> None:
    path = result.path
    assert path[0] == pytest.approx(start.as_tuple())
    assert path[-1] == pytest.approx((goal.x, goal.y, wrap_angle(goal.yaw)))
    assert math.hypot(*(path[-2, :2] - path[-1, :2])) <= cfg.goal_tolerance_m + 1e-9
    controls = result.stats["controls"]
    assert len(controls) == len(path) - 2
    length = 0.0
    for pose, nxt, k in zip(path[:-2], path[1:-1], controls, strict=True):
        end, pts = apply(pose, k, cfg.controls)
        np.testing.assert_allclose(end[:2], nxt[:2], atol=1e-9)  # each edge is exactly one control
        assert abs(wrap_angle(end[2] - nxt[2])) < 1e-9
        # between samples the disc may graze an obstacle by step^2 / (8 r) <= r / 128
        assert shrunk(cs).points_free(pts).all(), "the swept footprint leaves free space"
        length += cfg.controls[k][0]
    assert cs.segment_free(tuple(path[-2, :2]), tuple(path[-1, :2]))
    length += math.hypot(*(path[-1, :2] - path[-2, :2]))
    assert result.path_length_m == pytest.approx(length)
    tree = result.tree
    assert tree.size == result.tree_size and tree.parent[0] == -1 and (tree.parent[1:] < np.arange(1, tree.size)).all()
    # memo: a (node, control) pair is applied at most once
    pairs = set(zip(tree.parent[1:].tolist(), tree.control[1:].tolist(), strict=True))
    assert len(pairs) == tree.size - 1


@pytest.mark.parametrize("metric", ["nf", "l2"])
@pytest.mark.parametrize("p_random", [0.0, 0.2])
def test_plans_out_of_the_bug_trap(trap, metric: str, p_random: float) -> None:
    cs, start, goal = trap
    cfg = RRTConfig(metric=metric, random_control_probability=p_random)
    result = RRTPlanner(cs, cfg).plan(start, goal, rng=np.random.default_rng(3), time_limit_s=60)
    check_plan(result, cs, start, goal, cfg)
    assert result.metric == metric


def test_nf_grows_a_much_smaller_tree_than_l2(trap) -> None:
    cs, start, goal = trap
    sizes = {}
    for metric in ("nf", "l2"):
        planner = RRTPlanner(cs, RRTConfig(metric=metric))
        sizes[metric] = np.median(
            [planner.plan(start, goal, rng=np.random.default_rng(s), time_limit_s=60).tree_size for s in range(3)]
        )
    assert sizes["nf"] * 3 < sizes["l2"]


def test_same_seed_same_plan(trap) -> None:
    cs, start, goal = trap
    for metric in ("nf", "l2"):
        planner = RRTPlanner(cs, RRTConfig(metric=metric, random_control_probability=0.1))
        a = planner.plan(start, goal, rng=np.random.default_rng(11), time_limit_s=60)
        b = planner.plan(start, goal, rng=np.random.default_rng(11), time_limit_s=60)
        np.testing.assert_array_equal(a.path, b.path)
        np.testing.assert_array_equal(a.tree.x, b.tree.x)
        c = planner.plan(start, goal, rng=np.random.default_rng(12), time_limit_s=60)
        assert c.tree_size != a.tree_size or not np.array_equal(c.path, a.path)


def test_prune_revisits_keeps_states_distinct(trap) -> None:
    cs, start, goal = trap
    cfg = RRTConfig(metric="l2")
    r = RRTPlanner(cs, cfg).plan(start, goal, rng=np.random.default_rng(0), time_limit_s=60)
    t = r.tree
    b = np.floor(((t.yaw - t.yaw[0]) * cfg.heading_bins / (2 * math.pi)) + 0.5) % cfg.heading_bins
    keys = set(zip(np.floor(t.x / cfg.revisit_cell_m).tolist(), np.floor(t.y / cfg.revisit_cell_m).tolist(), b.tolist(), strict=True))
    assert len(keys) == t.size


def test_start_at_goal_is_a_one_segment_plan(trap) -> None:
    cs, start, _ = trap
    goal = Pose2D(start.x + 0.05, start.y, 1.0)
    r = RRTPlanner(cs).plan(start, goal, rng=np.random.default_rng(0), time_limit_s=1)
    assert r.path.shape == (2, 3) and r.tree_size == 1


def open_map() -> ConfigurationSpace:
    data = np.zeros((40, 40), dtype=np.int8)
    data[18:22, 18:22] = 100
    data[0:8, 30:40] = 100
    return ConfigurationSpace(OccupancyMap(data, 0.05))


@pytest.mark.parametrize(
    ("start", "goal", "exc", "match"),
    [
        (Pose2D(-0.5, 0.5, 0), Pose2D(0.5, 0.5, 0), StartOutsideMap, r"start \(-0.500, 0.500\) lies outside the 40x40 map"),
        (Pose2D(1.0, 1.0, 0), Pose2D(0.5, 0.5, 0), StartOccupied, r"start \(1.000, 1.000\) lies in an obstacle"),
        (Pose2D(0.86, 1.0, 0), Pose2D(0.5, 0.5, 0), StartOccupied, "less than the footprint radius 0.12 m"),
        (Pose2D(0.5, 0.5, 0), Pose2D(2.5, 0.5, 0), GoalOutsideMap, r"goal \(2.500, 0.500\) lies outside"),
        (Pose2D(0.5, 0.5, 0), Pose2D(1.8, 0.2, 0), GoalOccupied, r"goal \(1.800, 0.200\) lies in an obstacle"),
    ],
)
def test_bad_end_points(start: Pose2D, goal: Pose2D, exc: type, match: str) -> None:
    with pytest.raises(exc, match=match):
        RRTPlanner(open_map()).plan(start, goal, rng=np.random.default_rng(0), time_limit_s=1)


def test_unreachable_goal_nf() -> None:
    data = np.zeros((40, 40), dtype=np.int8)
    data[:, 20] = 100
    cs = ConfigurationSpace(OccupancyMap(data, 0.05))
    with pytest.raises(NoPathFound, match="is not reachable from start"):
        RRTPlanner(cs).plan(Pose2D(0.3, 1.0, 0), Pose2D(1.7, 1.0, 0), rng=np.random.default_rng(0), time_limit_s=5)


def test_enclosed_start_exhausts_the_tree_l2() -> None:
    data = np.zeros((20, 40), dtype=np.int8)
    data[:, 14] = 100
    cs = ConfigurationSpace(OccupancyMap(data, 0.05))
    with pytest.raises(NoPathFound, match="every tree node is exhausted") as info:
        RRTPlanner(cs, RRTConfig(metric="l2")).plan(
            Pose2D(0.2, 0.5, 0), Pose2D(1.7, 0.5, 0), rng=np.random.default_rng(0), time_limit_s=60
        )
    assert info.value.stats["tree_size"] > 10


def test_timeout_with_an_injected_clock(trap) -> None:
    cs, start, goal = trap
    ticks = itertools.count()
    with pytest.raises(PlanningTimeout, match="no path within the time limit of 5 s") as info:
        RRTPlanner(cs, RRTConfig(metric="l2", check_every=1)).plan(
            start, goal, rng=np.random.default_rng(0), time_limit_s=5.0, clock=lambda: float(next(ticks))
        )
    assert info.value.stats["iterations"] >= 1 and info.value.stats["tree"].size >= 1


def test_cancel(trap) -> None:
    cs, start, goal = trap
    with pytest.raises(NoPathFound, match="cancelled"):
        RRTPlanner(cs, RRTConfig(metric="l2", check_every=1)).plan(
            start, goal, rng=np.random.default_rng(0), time_limit_s=60, should_stop=lambda: True
        )


def test_max_nodes(trap) -> None:
    cs, start, goal = trap
    with pytest.raises(NoPathFound, match="max_nodes = 50"):
        RRTPlanner(cs, RRTConfig(metric="l2", max_nodes=50)).plan(start, goal, rng=np.random.default_rng(0), time_limit_s=60)


def test_bad_time_limit(trap) -> None:
    cs, start, goal = trap
    with pytest.raises(ValueError, match="time limit 0 s must be a positive number"):
        RRTPlanner(cs).plan(start, goal, rng=np.random.default_rng(0), time_limit_s=0)


def test_all_errors_are_planning_errors() -> None:
    for exc in (GoalOccupied, GoalOutsideMap, NoPathFound, PlanningTimeout, StartOccupied, StartOutsideMap):
        assert issubclass(exc, PlanningError)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"metric": "manhattan"}, "metric 'manhattan' must be 'nf' or 'l2'"),
        ({"controls": ()}, "needs 1..16 controls"),
        ({"controls": ((-0.1, 0.0),)}, "needs a length >= 0"),
        ({"controls": ((0.0, 0.0),)}, "does not move"),
        ({"controls": ((0.1, 7.0),)}, r"\|turn\| < 2 pi"),
        ({"controls": ((0.1, 0.0), (0.1, 0.0))}, "has duplicates"),
        ({"goal_bias": 1.5}, r"goal_bias 1.5 must lie in \[0, 1\]"),
        ({"random_control_probability": -0.1}, "random_control_probability"),
        ({"goal_tolerance_m": 0.0}, "goal_tolerance_m 0.0 must be a positive number"),
        ({"heading_weight_m": math.inf}, "heading_weight_m"),
        ({"sweep_step_m": -1.0}, "sweep_step_m"),
        ({"heading_bins": 0}, "heading_bins 0 must lie in 1..64"),
        ({"heading_bins": 65}, "heading_bins 65"),
        ({"nf_band": math.nan}, "nf_band nan must be finite"),
        ({"max_nodes": 1}, "max_nodes 1"),
        ({"connectivity": 6}, "connectivity 6"),
        ({"check_every": 0}, "check_every 0"),
    ],
)
def test_bad_config(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        RRTConfig(**kwargs)


def test_control_sweeps_follow_the_arc() -> None:
    sw = control_sweeps(DEFAULT_CONTROLS, 0.01)
    assert sw.shape[0] == 3 and sw.shape[2] == 3
    np.testing.assert_allclose(sw[0, -1], [0.12, 0.0, 0.0], atol=1e-12)
    # a turning arc: radius L / turn, end at (R sin a, R (1 - cos a))
    length, turn = DEFAULT_CONTROLS[1]
    radius = length / turn
    np.testing.assert_allclose(sw[1, -1], [radius * math.sin(turn), radius * (1 - math.cos(turn)), turn], atol=1e-12)
    steps = np.hypot(*np.diff(sw[1, :, :2], axis=0).T)
    assert steps.max() <= 0.01 + 1e-12


def test_turn_in_place_frees_a_robot_facing_a_wall() -> None:
    from ntuhr_planning.rrt import WITH_TURN_IN_PLACE

    data = np.zeros((40, 40), dtype=np.int8)
    data[:, 10] = 100  # a wall 0.5 m ahead... and 0.3 m to the right
    data[:, 0:3] = 100
    cs = ConfigurationSpace(OccupancyMap(data, 0.05))
    start, goal = Pose2D(0.33, 1.0, 0.0), Pose2D(0.3, 1.8, 0.0)
    with pytest.raises(NoPathFound, match="exhausted"):
        RRTPlanner(cs, RRTConfig(metric="nf")).plan(start, goal, rng=np.random.default_rng(0), time_limit_s=30)
    cfg = RRTConfig(metric="nf", controls=WITH_TURN_IN_PLACE)
    r = RRTPlanner(cs, cfg).plan(start, goal, rng=np.random.default_rng(0), time_limit_s=30)
    check_plan(r, cs, start, goal, cfg)
    assert any(cfg.controls[k][0] == 0 for k in r.stats["controls"])


def _reference_navigation_function(cs: ConfigurationSpace, goal: Pose2D) -> np.ndarray:
    """The whole NF1 wave as the planner extends it, from the plain heapq Dijkstra of
    test_nf1.py (not the planner's csgraph wave): one diagonal step past the free cells."""
    from scipy import ndimage

    from tests.unit.planning.test_nf1 import reference_dijkstra

    cell = cs.omap.world_to_cell(goal.x, goal.y)
    assert cs.free[cell]
    nf = reference_dijkstra(cs.free, cell, 8, False)
    near = ndimage.minimum_filter(nf, size=3, mode="constant", cval=np.inf) + math.sqrt(2.0)
    return np.where(np.isfinite(nf), nf, near)


def test_nf_band_gives_the_same_plan_as_the_full_wave() -> None:
    """The banded wave (run to 1x the octile distance, grown 4x until it covers the start)
    leaves most of the grid unvalued, and the search makes, from the same random stream, the
    plan it makes with the whole wave of an independent Dijkstra: it only ever needed values
    inside the band."""
    data = np.zeros((200, 200), np.int8)  # 10 m x 10 m, a pillar beside the way
    data[104:108, 98:102] = 100
    cs = ConfigurationSpace(OccupancyMap(data, 0.05))
    start, goal = Pose2D(4.4, 5.0, 0.5), Pose2D(5.6, 5.0, 0.0)
    # 8-connected: the band applies only to the octile Dijkstra wave (the default 4-connected
    # breadth-first wave always runs whole, so a default config compares the whole wave with itself)
    banded = RRTPlanner(cs, RRTConfig(connectivity=8, nf_band=1.0, nf_band_min_cells=0))
    nf = banded._navigation_function(start, goal)
    unvalued = np.isinf(nf[cs.free]).mean()
    assert unvalued > 0.3, f"the band covers {1 - unvalued:.0%} of the free cells: it did not cut the wave"
    full = RRTPlanner(cs, RRTConfig(connectivity=8, nf_band=0.0))
    ref = _reference_navigation_function(cs, goal)
    full._navigation_function = lambda s, g: ref  # the search itself is the planner's own
    a = full.plan(start, goal, rng=np.random.default_rng(4), time_limit_s=30)
    b = banded.plan(start, goal, rng=np.random.default_rng(4), time_limit_s=30)
    check_plan(b, cs, start, goal, RRTConfig())
    np.testing.assert_array_equal(a.path, b.path)
    # inside the band the exact values; on its rim (one step past it) never below them
    finite = np.isfinite(nf) & cs.free
    assert (nf[finite] >= ref[finite] - 1e-9).all()
    inside = finite & (ref < 24 + 8 - 1)  # the band: 1x the octile distance (24 cells) + 8
    np.testing.assert_allclose(nf[inside], ref[inside])
