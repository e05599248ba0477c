"""Footstep generator: bounds, alternation, free soles, the final pair, errors naming the step."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from ntuhr_common.types import OccupancyMap
from ntuhr_description.feet import FootstepLimits, sole_corners
from ntuhr_planning.errors import FootstepError
from ntuhr_planning.footsteps import (
    MAX_WIDENING_M,  # noqa: E402  (a landing sole may move outward this much)
    generate_footsteps,
    step_centres,
    step_metrics,
)
from ntuhr_planning.grid import ConfigurationSpace
from ntuhr_planning.rrt import RRTPlanner
from ntuhr_planning.synthetic import bug_trap

pytestmark = pytest.mark.unit
LIM = FootstepLimits()
REPORT = FootstepLimits.report()  # L_max1 0.08 m, L_max2 0.06 m, theta_max1 0.35 rad, theta_max2 0.2 rad


def check_invariants(steps, limits: FootstepLimits, path: np.ndarray) -> None:
    sides = [s.side for s in steps]
    assert all(a != b for a, b in zip(sides, sides[1:], strict=False)), "sides must alternate"
    m = step_metrics(steps, limits)
    assert (m[:, 0] <= limits.step_bound_m + MAX_WIDENING_M + 1e-9).all()
    assert (m[:, 1] <= limits.turn_bound_rad + 1e-9).all()
    # the last pair stands side by side at the goal pose
    a, b = steps[-2], steps[-1]
    gx, gy, gyaw = path[-1]
    assert {a.side, b.side} == {"left", "right"}
    left, right = (a, b) if a.side == "left" else (b, a)
    for foot in (left, right):
        assert abs((foot.yaw - gyaw + math.pi) % (2 * math.pi) - math.pi) < 1e-9
    assert ((left.x + right.x) / 2, (left.y + right.y) / 2) == pytest.approx((gx, gy))
    # W apart, or wider by what kept the soles apart in a tight turn (both widened alike, so the
    # pair stays centred on the goal)
    sep = math.hypot(left.x - right.x, left.y - right.y)
    assert limits.foot_separation_m - 1e-9 <= sep <= limits.foot_separation_m + 2 * MAX_WIDENING_M + 1e-9
    # left foot on the left: normal (-sin, cos) points from the right sole to the left one
    assert (left.x - right.x) * -math.sin(gyaw) + (left.y - right.y) * math.cos(gyaw) > 0


def test_straight_line_is_split_into_nominal_steps() -> None:
    path = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0]])
    steps = generate_footsteps(path, LIM)
    assert len(steps) == 11  # ceil(0.6 / L_max1) = 10 steps, then the trailing foot joins
    m = step_metrics(steps, LIM)
    np.testing.assert_allclose(m[:-1, 0], 0.06)
    assert steps[0].side == "left" and steps[0].y == pytest.approx(0.04)
    assert steps[1].side == "right" and steps[1].y == pytest.approx(-0.04)
    check_invariants(steps, LIM, path)


def test_short_step_kept_whole_by_the_hysteresis() -> None:
    c = step_centres(np.array([[0, 0, 0], [0.075, 0, 0.3]]), LIM)  # over L_max1/theta_max1, under L_max2/theta_max2
    assert c.shape == (1, 3)
    c = step_centres(np.array([[0, 0, 0], [0.085, 0, 0.0]]), LIM)  # over L_max2: split by L_max1
    assert c.shape == (2, 3)
    np.testing.assert_allclose(c[:, 0], [0.0425, 0.085])


def test_turn_in_place_is_interpolated_by_theta_max1() -> None:
    path = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, math.pi / 2]])
    steps = generate_footsteps(path, LIM)
    n = math.ceil((math.pi / 2) / LIM.turn_max1_rad)
    assert len(steps) == n + 1
    m = step_metrics(steps, LIM)
    assert (m[:, 0] < 1e-9).all() and (m[:, 1] <= LIM.turn_max1_rad + 1e-9).all()
    assert steps[0].side == "left"  # inside foot of a left turn leads
    check_invariants(steps, LIM, path)


def test_right_turn_leads_with_the_right_foot() -> None:
    steps = generate_footsteps(np.array([[0, 0, 0], [0.05, -0.01, -0.3]]), LIM)
    assert steps[0].side == "right"
    assert generate_footsteps(np.array([[0, 0, 0], [0.05, -0.01, -0.3]]), FootstepLimits(first_side="left"))[0].side == "left"


def test_single_pose_path_gives_the_pair() -> None:
    steps = generate_footsteps(np.array([[0.5, 0.5, 1.0]]), LIM)
    assert len(steps) == 2
    check_invariants(steps, LIM, np.array([[0.5, 0.5, 1.0]]))


@settings(max_examples=60, deadline=None)
@example(seed=18888921, n=2, max_len=0.0, max_turn=0.625)  # the goal pair's sole widened on one side only
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(2, 12),
    max_len=st.floats(0.0, 0.5),
    max_turn=st.floats(0.0, 3.0),
)
@pytest.mark.parametrize("limits", [LIM, REPORT], ids=["adapted", "report"])
def test_random_paths_keep_every_invariant(limits: FootstepLimits, seed: int, n: int, max_len: float,
                                           max_turn: float) -> None:
    rng = np.random.default_rng(seed)
    # paths like the planner's: arcs whose heading is their tangent (each chord points along
    # the mean of its end headings), which is what the generator's steps 1-7 assume
    yaw = np.concatenate([[0.0], np.cumsum(rng.uniform(-max_turn, max_turn, n))])
    step = rng.uniform(0, max_len, n)
    chord = (yaw[:-1] + yaw[1:]) / 2
    xy = np.vstack([[0.0, 0.0], np.cumsum(np.stack([step * np.cos(chord), step * np.sin(chord)], axis=1), axis=0)])
    path = np.column_stack([xy, yaw])
    steps = generate_footsteps(path, limits)
    check_invariants(steps, limits, path)
    # the centres follow the path: each centre lies on a path segment
    centres = step_centres(path, limits)
    assert centres[-1] == pytest.approx(path[-1][:2].tolist() + [float((path[-1, 2] + math.pi) % (2 * math.pi) - math.pi)])


def test_planned_path_footsteps_are_free_and_within_bounds() -> None:
    omap, start, goal = bug_trap(size_m=4.0, cavity_m=1.5, opening_m=0.6)
    cs = ConfigurationSpace(omap)
    result = RRTPlanner(cs).plan(start, goal, rng=np.random.default_rng(1), time_limit_s=30)
    steps = generate_footsteps(result.path, LIM, cs)
    check_invariants(steps, LIM, result.path)
    pts = np.concatenate([sole_corners(steps, LIM.sole_length_m, LIM.sole_width_m).reshape(-1, 2)])
    assert cs.points_free(pts, raw=True).all()


def test_sole_on_an_obstacle_names_the_step() -> None:
    data = np.zeros((40, 40), dtype=np.int8)
    data[22, 20] = 100  # one occupied cell at x 1.00..1.05, y 1.10..1.15
    cs = ConfigurationSpace(OccupancyMap(data, 0.05), footprint_radius_m=0.0)
    path = np.array([[0.5, 1.06, 0.0], [1.5, 1.06, 0.0]])
    with pytest.raises(FootstepError, match=r"footstep \d+ of 18 \(left sole at \(1\.\d+, 1\.100\).*overlaps an obstacle at cell \(22, 20\)"):
        generate_footsteps(path, LIM, cs)


def test_sole_leaving_the_map_names_the_step() -> None:
    cs = ConfigurationSpace(OccupancyMap(np.zeros((20, 20), np.int8), 0.05), footprint_radius_m=0.0)
    with pytest.raises(FootstepError, match=r"footstep 1 of 3 \(right sole at \(0.600, -0.020\), yaw 0.000\) leaves the map"):
        generate_footsteps(np.array([[0.5, 0.02, 0.0], [0.6, 0.02, 0.0]]), LIM, cs)


@pytest.mark.parametrize(
    ("path", "match"),
    [
        (np.zeros((3, 2)), r"\(N, 3\) array"),
        (np.zeros((0, 3)), "N >= 1"),
        (np.array([[0, 0, 0], [np.nan, 0, 0]]), "non-finite"),
    ],
)
def test_bad_paths(path: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        generate_footsteps(path, LIM)


# ---- the report's generator (steps 1-8 as written; every count below is done on paper) ----


def test_report_interpolates_to_exactly_l_max1_and_continues_from_there() -> None:
    # one 0.20 m segment: 0.08 (exactly L_max1), 0.16 (again), then 0.04 <= L_max2 is one step
    c = step_centres(np.array([[0, 0, 0], [0.2, 0, 0]]), REPORT)
    np.testing.assert_allclose(c[:, 0], [0.08, 0.16, 0.20], atol=1e-9)
    # the adapted default cuts it in ceil(0.20 / 0.06) = 4 equal pieces
    np.testing.assert_allclose(step_centres(np.array([[0, 0, 0], [0.2, 0, 0]]), LIM)[:, 0], [0.05, 0.1, 0.15, 0.2])
    # two 0.12 m strides (the report's straight control): 0.08, the remaining 0.04 to the pose
    # (the next pose is 0.16 away: the compared point stops at the first), 0.20, 0.24
    c = step_centres(np.array([[0, 0, 0], [0.12, 0, 0], [0.24, 0, 0]]), REPORT)
    np.testing.assert_allclose(c[:, 0], [0.08, 0.12, 0.20, 0.24], atol=1e-9)


def test_report_merges_short_segments_up_to_l_max2() -> None:
    # 15 segments of 2 cm: the compared point runs to 6 cm (L_max2) each time: 5 steps
    path = np.array([[0.02 * i, 0.0, 0.0] for i in range(16)])
    c = step_centres(path, REPORT)
    np.testing.assert_allclose(c[:, 0], [0.06, 0.12, 0.18, 0.24, 0.30], atol=1e-9)
    assert step_centres(path, LIM).shape == (15, 3)  # the adapted default: one step per segment
    steps = generate_footsteps(path, REPORT)
    assert len(steps) == 6  # five steps, then the trailing foot joins the leading one
    check_invariants(steps, REPORT, path)


def test_report_merges_up_to_theta_max2() -> None:
    # 2 cm and 0.08 rad per segment: 3 segments are 0.24 rad > theta_max2 = 0.2, so two merge
    # (4 cm, 0.16 rad) into each step: 8 segments give 4 steps
    yaw = 0.08 * np.arange(9)
    mid = (yaw[:-1] + yaw[1:]) / 2  # arcs like the planner's: each chord along its mean heading
    xy = np.vstack([[0.0, 0.0], np.cumsum(0.02 * np.stack([np.cos(mid), np.sin(mid)], axis=1), axis=0)])
    path = np.column_stack([xy, yaw])
    c = step_centres(path, REPORT)
    assert c.shape == (4, 3)
    np.testing.assert_allclose(c[:, 2], [0.16, 0.32, 0.48, 0.64], atol=1e-9)


def test_report_turn_in_place_steps_by_theta_max1() -> None:
    # 1.0 rad in place: 0.35, 0.70 (exactly theta_max1 each), then 0.30 <= theta_max1 is one step
    c = step_centres(np.array([[1, 1, 0], [1, 1, 1.0]]), REPORT)
    np.testing.assert_allclose(c[:, 2], [0.35, 0.70, 1.0], atol=1e-9)
    np.testing.assert_allclose(c[:, :2], 1.0)


def test_report_step_between_l_max2_and_l_max1_is_one_step() -> None:
    # step 7: 7 cm is over L_max2 (no merge) but within L_max1: one step
    c = step_centres(np.array([[0, 0, 0], [0.07, 0, 0], [0.14, 0, 0]]), REPORT)
    np.testing.assert_allclose(c[:, 0], [0.07, 0.14], atol=1e-9)


def test_report_steps_on_an_arc_stay_on_it() -> None:
    # a 0.084 m arc turning pi/6 (a report control): over theta_max1 before it is over L_max1
    # (0.35 rad come after 0.056 m), so the first step turns exactly theta_max1, on the arc,
    # and the remaining 0.17 rad / 0.028 m merge into the second
    dtheta, length = math.pi / 6, 0.084
    radius = length / dtheta
    chord = 2 * radius * math.sin(dtheta / 2)
    path = np.array([[0, 0, 0], [chord * math.cos(dtheta / 2), chord * math.sin(dtheta / 2), dtheta]])
    c = step_centres(path, REPORT)
    assert c.shape == (2, 3)
    x, y, t = c[0]
    assert t == pytest.approx(0.35, abs=1e-9)
    assert (x, y) == pytest.approx((radius * math.sin(t), radius * (1 - math.cos(t))), abs=1e-9)
    assert c[1] == pytest.approx(path[1], abs=1e-9)


def test_report_limits_keep_step_1_roles() -> None:
    assert (REPORT.step_bound_m, REPORT.turn_bound_rad) == (0.08, 0.35)
    assert (LIM.step_bound_m, LIM.turn_bound_rad) == (0.08, 0.35)
    with pytest.raises(ValueError, match="L_max1 is the upper bound"):
        FootstepLimits(mode="report")  # the adapted numbers (L_max1 0.06 < L_max2 0.08) in report mode
    with pytest.raises(ValueError, match="theta_max1 is the upper bound"):
        FootstepLimits.report(turn_max2_rad=0.4)
    with pytest.raises(ValueError, match="footstep mode"):
        FootstepLimits(mode="paper")  # type: ignore[arg-type]


def test_report_planned_path_footsteps_are_free_and_within_bounds() -> None:
    omap, start, goal = bug_trap(size_m=4.0, cavity_m=1.5, opening_m=0.6)
    cs = ConfigurationSpace(omap)
    result = RRTPlanner(cs).plan(start, goal, rng=np.random.default_rng(1), time_limit_s=30)
    steps = generate_footsteps(result.path, REPORT, cs)
    check_invariants(steps, REPORT, result.path)


def test_report_goal_join_is_cut_in_equal_pieces_within_the_merge_bounds() -> None:
    # the last segment is no control (its chord, 45 deg, is not along its mean heading, 57 deg):
    # the planner's straight join to the goal; 2.0 rad are cut in ceil(2.0 / theta_max2) = 10
    # equal pieces after the scan's 0.08 and 0.12 on the stride
    path = np.array([[0, 0, 0], [0.12, 0, 0], [0.15, 0.03, 2.0]])
    c = step_centres(path, REPORT)
    assert c.shape == (12, 3)
    np.testing.assert_allclose(c[:2, 0], [0.08, 0.12], atol=1e-9)
    np.testing.assert_allclose(np.diff(c[1:, 2]), 0.2, atol=1e-9)
    check_invariants(generate_footsteps(path, REPORT), REPORT, path)
