"""The planner node in-process: plans on /map + /odom + /goal_pose, survives every bad input."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

pytestmark = pytest.mark.node

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import OccupancyGrid, Odometry, Path  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from ntuhr_bringup.conversions import (  # noqa: E402
    footsteps_to_markers,
    map_to_occupancy_grid,
    markers_to_footsteps,
    occupancy_grid_to_map,
    path_to_poses,
    pose2d_to_pose,
)
from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED  # noqa: E402
from ntuhr_common.types import OccupancyMap, Pose2D  # noqa: E402
from ntuhr_planning.footsteps import with_stance_pair  # noqa: E402
from ntuhr_planning.grid import ConfigurationSpace  # noqa: E402
from ntuhr_planning.planner import FootstepPlanner, with_disc_free  # noqa: E402
from ntuhr_planning.planner_node import PlannerNode  # noqa: E402
from ntuhr_planning.synthetic import bug_trap  # noqa: E402
from tests.helpers import NodeHarness, assert_walkable_footsteps, parameter_overrides, spin_until  # noqa: E402


class Harness(NodeHarness):
    def __init__(self, ctx, **params) -> None:
        node = PlannerNode(context=ctx, parameter_overrides=parameter_overrides(params))
        super().__init__(ctx, node, "planner_test_io", threads=1)
        self.map_pub = self.io.create_publisher(OccupancyGrid, "/map", QOS_LATCHED)
        self.goal_pub = self.io.create_publisher(PoseStamped, "/goal_pose", QOS_DEFAULT)
        self.odom_pub = self.io.create_publisher(Odometry, "/odom", QOS_DEFAULT)
        self.footsteps: list[MarkerArray] = []
        self.plans: list[Path] = []
        self.diags: list[str] = []
        self.statuses: list[tuple[str, dict[str, str]]] = []  # (message, values) of the planner's status
        self.io.create_subscription(MarkerArray, "/footsteps", self.footsteps.append, QOS_LATCHED)
        self.io.create_subscription(Path, "/plan", self.plans.append, QOS_LATCHED)
        self.io.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, QOS_DEFAULT)
        self.status: list[dict] = []  # /planner/status, decoded
        self.io.create_subscription(String, "/planner/status", lambda m: self.status.append(json.loads(m.data)),
                                    QOS_LATCHED)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.diags.extend(s.message for s in msg.status)
        self.statuses.extend((s.message, {kv.key: kv.value for kv in s.values}) for s in msg.status
                             if s.name == "planner")

    def plan_statuses(self) -> list[dict[str, str]]:
        """The values of every distinct published-plan status, in order (it is republished each second)."""
        out: list[dict[str, str]] = []
        for message, values in self.statuses:
            if message.startswith("plan: ") and (not out or out[-1]["plan_index"] != values["plan_index"]):
                out.append(values)
        return out

    def send_map(self, omap: OccupancyMap, frame: str = "map") -> None:
        msg = map_to_occupancy_grid(omap)
        msg.header.frame_id = frame
        self.map_pub.publish(msg)

    def send_odom(self, pose: Pose2D, frame: str = "odom", speed_mps: float = 0.0) -> None:
        msg = Odometry()
        msg.header.frame_id = frame
        msg.pose.pose = pose2d_to_pose(pose)
        msg.twist.twist.linear.x = speed_mps
        self.odom_pub.publish(msg)

    def send_still_odom(self, pose: Pose2D) -> None:
        """One /odom of a robot standing at ``pose``, at most every 20 ms (an odometry rate,
        not a flood: a spin loop publishing as fast as it can starves the planner's worker
        thread of the GIL, and a replan then took 10-25 s instead of milliseconds)."""
        now = time.monotonic()
        if now - getattr(self, "_last_still_odom", 0.0) >= 0.02:
            self._last_still_odom = now
            self.send_odom(pose)

    def send_goal(self, x: float, y: float, yaw: float, frame: str = "map") -> None:
        msg = PoseStamped()
        msg.header.frame_id = frame
        msg.pose.position.x, msg.pose.position.y = x, y
        msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        self.goal_pub.publish(msg)

    def wait_matched(self) -> None:
        spin_until(self.ex, lambda: self.goal_pub.get_subscription_count() > 0 and self.odom_pub.get_subscription_count() > 0
                   and self.map_pub.get_subscription_count() > 0
                   and self.node.steps_pub.get_subscription_count() > 0, 10, "discovery")

    def first_plan_in_an_empty_room(self) -> np.ndarray:
        """A 3 m x 3 m free map, the robot at (0.5, 1.5), a goal at (2.5, 1.5): its first plan."""
        data = np.zeros((60, 60), dtype=np.int8)
        self.wait_matched()
        self.send_map(OccupancyMap(data, 0.05))
        self.send_odom(Pose2D(0.5, 1.5, 0.0))
        self.send_goal(2.5, 1.5, 0.0)
        spin_until(self.ex, lambda: len(self.footsteps) >= 1, 30, "/footsteps")
        return data

    def wait_diag(self, text: str, timeout_s: float = 10) -> None:
        spin_until(self.ex, lambda: any(text in d for d in self.diags), timeout_s, f"diagnostics saying {text!r}")


@pytest.fixture
def harness(ros_context):
    h = Harness(ros_context, time_limit_s=10.0)
    yield h
    h.close()


def test_plans_then_replans_on_a_new_goal(harness: Harness) -> None:
    omap, start, goal = bug_trap(size_m=4.0, cavity_m=1.5, opening_m=0.6)
    cs = ConfigurationSpace(omap)
    harness.wait_matched()
    harness.send_map(omap)
    harness.send_odom(start)
    harness.send_goal(goal.x, goal.y, goal.yaw)
    spin_until(harness.ex, lambda: len(harness.footsteps) >= 1 and len(harness.plans) >= 1, 30, "/footsteps")
    steps = markers_to_footsteps(harness.footsteps[-1])
    assert_walkable_footsteps(steps, cs, goal)
    poses = path_to_poses(harness.plans[-1])
    assert (poses[0].x, poses[0].y) == pytest.approx((start.x, start.y))
    assert (poses[-1].x, poses[-1].y) == pytest.approx((goal.x, goal.y))
    harness.wait_diag("plan: ")
    # a second goal: a second plan that ends there
    goal2 = Pose2D(0.5, 0.5, math.pi / 2)
    harness.send_goal(goal2.x, goal2.y, goal2.yaw)

    def odom_and_plan() -> bool:  # the walk stops first; the plan follows once /odom is still
        harness.send_still_odom(start)
        return len(harness.footsteps) >= 3

    spin_until(harness.ex, odom_and_plan, 30, "the second /footsteps")
    assert markers_to_footsteps(harness.footsteps[1]) == []
    assert_walkable_footsteps(markers_to_footsteps(harness.footsteps[-1]), cs, goal2)


def test_replans_when_the_map_changes(harness: Harness) -> None:
    data = harness.first_plan_in_an_empty_room()
    blocked = data.copy()
    blocked[10:50, 28:32] = 100  # a wall across the straight line
    harness.send_map(OccupancyMap(blocked, 0.05))
    # the walk is stopped first (an empty /footsteps), the new plan comes once /odom is still
    spin_until(harness.ex, lambda: len(harness.footsteps) >= 2, 30, "the stop")
    assert markers_to_footsteps(harness.footsteps[1]) == []
    harness.wait_diag("stopping to plan again from standing")

    def odom_and_replan() -> bool:
        harness.send_still_odom(Pose2D(0.5, 1.5, 0.0))
        return len(harness.footsteps) >= 3

    spin_until(harness.ex, odom_and_replan, 30, "a replanned /footsteps")
    assert_walkable_footsteps(markers_to_footsteps(harness.footsteps[-1]), ConfigurationSpace(OccupancyMap(blocked, 0.05)), Pose2D(2.5, 1.5, 0))


def _core_footsteps(harness: Harness, data: np.ndarray, start: Pose2D, goal: Pose2D, plan_index: int):
    """The footsteps the core plans from the stream (seed, plan_index), as /footsteps carries them
    (led by the stance pair they were planned from)."""
    config = harness.node.config
    sent = serialize_message(map_to_occupancy_grid(OccupancyMap(data, 0.05)))
    omap = occupancy_grid_to_map(deserialize_message(sent, OccupancyGrid))  # as the node got it: resolution float32
    omap = with_disc_free(omap, start.x, start.y, config.footprint_radius_m)
    seed = harness.node.get_parameter("seed").value
    plan = FootstepPlanner(omap, config).plan(start, goal, rng=np.random.default_rng([seed, plan_index]),
                                              time_limit_s=10.0)
    steps = with_stance_pair(plan.footsteps, (start.x, start.y, start.yaw), config.footsteps)
    return markers_to_footsteps(footsteps_to_markers(steps))


def test_diagnostics_carry_the_plan_index_and_the_replan_reason(harness: Harness) -> None:
    """plan_index k names the random stream (seed, k) the published plan was drawn from; a
    replan for the same goal says why."""
    start, goal = Pose2D(0.5, 1.5, 0.0), Pose2D(2.5, 1.5, 0.0)
    data = harness.first_plan_in_an_empty_room()
    spin_until(harness.ex, lambda: len(harness.plan_statuses()) >= 1, 10, "the plan's status")
    (first,) = harness.plan_statuses()
    # (the goal and the first /odom are served in either order: the later one triggers the plan)
    assert first["plan_reason"] in ("new goal", "first robot pose") and "replan_reason" not in first
    k1 = int(first["plan_index"])
    assert markers_to_footsteps(harness.footsteps[-1]) == _core_footsteps(harness, data, start, goal, k1)

    blocked = data.copy()
    blocked[10:50, 28:32] = 100  # a wall across the straight line: stop, then plan again from standing

    def odom_and_replan() -> bool:
        harness.send_still_odom(start)
        return len(harness.plan_statuses()) >= 2

    harness.send_map(OccupancyMap(blocked, 0.05))
    spin_until(harness.ex, odom_and_replan, 30, "the replan's status")
    second = harness.plan_statuses()[1]
    k2 = int(second["plan_index"])
    assert k2 > k1
    assert second["replan_reason"] == second["plan_reason"] == (
        "map changed: the updated map blocks the current plan (planned from standing)"
    )
    assert markers_to_footsteps(harness.footsteps[-1]) == _core_footsteps(harness, blocked, start, goal, k2)
    # a status that is not a plan keeps the values of the plan the robot is on
    harness.send_map(OccupancyMap(blocked, 0.05))
    grown = blocked.copy()
    grown[2:6, 2:6] = 100
    harness.send_map(OccupancyMap(grown, 0.05))
    harness.wait_diag("the current plan is still collision-free")
    kept = next(v for m, v in reversed(harness.statuses) if "still collision-free" in m)
    assert kept["plan_index"] == str(k2) and kept["replan_reason"] == second["replan_reason"]


def test_keeps_a_plan_that_a_map_update_does_not_block_and_stops_at_the_goal(harness: Harness) -> None:
    data = harness.first_plan_in_an_empty_room()
    grown = data.copy()
    grown[2:6, 2:6] = 100  # an obstacle far from the path: the walk goes on with the same plan
    harness.send_map(OccupancyMap(grown, 0.05))
    harness.wait_diag("the current plan is still collision-free")
    assert len(harness.footsteps) == 1
    # an obstacle under the robot (a wrong match, its own feet) must not stop it either
    under = grown.copy()
    under[29:31, 9:11] = 100  # x 0.45..0.55, y 1.45..1.55: within the footprint
    kept = sum("still collision-free" in d for d in harness.diags)
    harness.send_odom(Pose2D(0.5, 1.5, 0.0))
    harness.send_map(OccupancyMap(under, 0.05))
    spin_until(harness.ex, lambda: sum("still collision-free" in d for d in harness.diags) > kept, 10,
               "the plan kept on the map with an obstacle under the robot")
    assert harness.status[-1]["phase"] == "following" and harness.status[-1]["goal"] == [2.5, 1.5, 0.0]
    # the robot arrives: the goal is done, later map updates plan nothing
    harness.send_odom(Pose2D(2.47, 1.52, 0.0))
    harness.wait_diag("goal (2.50, 1.50) reached")
    spin_until(harness.ex, lambda: harness.status[-1]["phase"] == "reached", 10, "the status saying reached")
    assert harness.status[-1] == {"phase": "reached", "goal": None, "reached": [2.5, 1.5, 0.0], "plan_index": None,
                                  "frame": "map"}
    blocked = under.copy()
    blocked[10:50, 28:32] = 100
    harness.send_map(OccupancyMap(blocked, 0.05))
    for _ in range(20):
        harness.ex.spin_once(timeout_sec=0.05)
    assert len(harness.footsteps) == 1


def test_a_reader_that_matches_after_the_plan_was_published_gets_it(harness: Harness) -> None:
    """The simulation's /footsteps subscription is volatile: a plan published before it matched
    would be lost, and the robot would never walk. A new reader is sent the plan nobody walks."""
    harness.first_plan_in_an_empty_room()
    plan = markers_to_footsteps(harness.footsteps[-1])
    late: list[MarkerArray] = []
    harness.io.create_subscription(MarkerArray, "/footsteps", late.append, QOS_DEFAULT)

    def odom_and_plan() -> bool:  # the next /odom after the match sends it
        harness.send_still_odom(Pose2D(0.5, 1.5, 0.0))
        return len(late) >= 1

    spin_until(harness.ex, odom_and_plan, 10, "the plan on a reader that matched after it")
    assert markers_to_footsteps(late[0]) == plan
    assert harness.node.diag.counter("plans_sent_again") == 1
    # the robot walks it: a new reader is not sent it again (a walker on it would start it anew)
    harness.send_odom(Pose2D(0.55, 1.5, 0.0), speed_mps=0.1)
    spin_until(harness.ex, lambda: harness.node.state.moved_since_plan, 10, "the moving /odom")
    later: list[MarkerArray] = []
    readers = harness.node.steps_pub.get_subscription_count()
    harness.io.create_subscription(MarkerArray, "/footsteps", later.append, QOS_DEFAULT)
    spin_until(harness.ex, lambda: harness.node.steps_pub.get_subscription_count() > readers, 10, "the match")
    for _ in range(10):
        harness.send_odom(Pose2D(0.55, 1.5, 0.0))
        harness.ex.spin_once(timeout_sec=0.05)
    assert later == [] and harness.node.diag.counter("plans_sent_again") == 1


def test_stops_the_robot_when_the_map_blocks_the_plan_and_no_other_exists(ros_context) -> None:
    harness = Harness(ros_context, time_limit_s=2.0, stop_to_replan=False)
    try:
        _blocked_then_clear(harness)
    finally:
        harness.close()


def _blocked_then_clear(harness: Harness) -> None:
    data = harness.first_plan_in_an_empty_room()
    walled = data.copy()
    walled[:, 28:32] = 100  # a wall right across the room: the goal is cut off
    harness.send_map(OccupancyMap(walled, 0.05))
    spin_until(harness.ex, lambda: len(harness.footsteps) >= 2, 30, "the stop")
    assert markers_to_footsteps(harness.footsteps[-1]) == []  # DELETEALL only: stop walking
    harness.wait_diag("stopped: the current plan is blocked")
    harness.send_map(OccupancyMap(data, 0.05))  # the wall was a mistake of the map: walk again
    spin_until(harness.ex, lambda: len(harness.footsteps) >= 3, 30, "a new plan")
    assert len(markers_to_footsteps(harness.footsteps[-1])) > 2


@pytest.mark.parametrize(
    ("action", "diag"),
    [
        (lambda h: h.send_goal(9.0, 9.0, 0.0), "lies outside the 60x60 map"),
        (lambda h: h.send_goal(1.5, 1.5, 0.0), "lies in an obstacle"),
        (lambda h: h.send_goal(float("nan"), 1.0, 0.0), "not finite"),
        (lambda h: h.send_goal(2.5, 0.5, 0.0, frame="odom"), "frame 'odom' is not 'map'"),
        (lambda h: h.send_map(OccupancyMap(np.zeros((5, 5), np.int8), 0.05), frame="world"), "frame 'world' is not 'map'"),
        (lambda h: h.map_pub.publish(OccupancyGrid()), "occupancy grid is empty"),
        (lambda h: h.send_odom(Pose2D(1.0, 1.0, 0.0), frame="base_link"), "frame 'base_link' is neither"),
    ],
)
def test_bad_inputs_are_reported_and_the_node_keeps_serving(harness: Harness, action, diag: str) -> None:
    data = np.zeros((60, 60), dtype=np.int8)
    data[25:35, 25:35] = 100
    omap = OccupancyMap(data, 0.05)
    harness.wait_matched()
    harness.send_map(omap)
    harness.send_odom(Pose2D(0.5, 0.5, 0.0))
    spin_until(harness.ex, lambda: any("waiting for a goal" in d for d in harness.diags), 10, "the map")
    action(harness)
    harness.wait_diag(diag)
    # still serving: a good goal gives a plan
    harness.send_map(omap)
    harness.send_odom(Pose2D(0.5, 0.5, 0.0))
    harness.send_goal(2.5, 2.5, 0.0)
    spin_until(harness.ex, lambda: len(harness.footsteps) >= 1, 30, "/footsteps after a bad input")
    assert_walkable_footsteps(markers_to_footsteps(harness.footsteps[-1]), ConfigurationSpace(omap), Pose2D(2.5, 2.5, 0))


def test_goal_before_odom_waits_then_plans(harness: Harness) -> None:
    omap = OccupancyMap(np.zeros((40, 40), np.int8), 0.05)
    harness.wait_matched()
    harness.send_map(omap)
    spin_until(harness.ex, lambda: any("waiting for a goal" in d for d in harness.diags), 10, "the map")
    harness.send_goal(1.5, 1.0, 0.0)
    harness.wait_diag("waiting for the robot pose")
    harness.send_odom(Pose2D(0.5, 1.0, 0.0))
    spin_until(harness.ex, lambda: len(harness.footsteps) >= 1, 30, "/footsteps")


def test_parameter_changes_are_validated(harness: Harness) -> None:
    from rclpy.parameter import Parameter

    bad = harness.node.set_parameters([Parameter("step_max1_m", value=0.09)])[0]
    assert not bad.successful and "L_max1 < L_max2" in bad.reason
    bad = harness.node.set_parameters([Parameter("metric", value="manhattan")])[0]
    assert not bad.successful and "metric 'manhattan'" in bad.reason
    ok = harness.node.set_parameters([Parameter("metric", value="l2")])[0]
    assert ok.successful and harness.node.config.rrt.metric == "l2"


def test_a_goal_beside_a_stray_cell_is_planned_to_a_free_point_and_reached_there(harness: Harness) -> None:
    data = np.zeros((60, 60), dtype=np.int8)
    data[30, 51] = 100  # a stray cell 0.075 m beside the goal (2.5, 1.5): the goal itself is blocked
    harness.wait_matched()
    harness.send_map(OccupancyMap(data, 0.05))
    harness.send_odom(Pose2D(0.5, 1.5, 0.0))
    harness.send_goal(2.5, 1.5, 0.0)
    spin_until(harness.ex, lambda: any("goal_moved_m" in v for _, v in harness.statuses), 30,
               "a plan to a free point near the goal")
    values = next(v for _, v in harness.statuses if "goal_moved_m" in v)
    assert 0 < float(values["goal_moved_m"]) <= 0.1
    end = path_to_poses(harness.plans[-1])[-1]
    # standing at the plan's end is arriving, even when that is farther than arrival_tolerance_m
    # from the goal itself
    moved = math.hypot(end.x - 2.5, end.y - 1.5)
    harness.node.set_parameters(parameter_overrides({"arrival_tolerance_m": moved / 2}))
    harness.send_odom(Pose2D(end.x, end.y, 0.0))
    harness.wait_diag("goal (2.50, 1.50) reached")


def test_the_report_switches_are_parameters(harness: Harness) -> None:
    from rclpy.parameter import Parameter

    from ntuhr_planning.controls import control_set

    assert harness.node.config.rrt.controls == control_set("robot")  # as `ntuhr plan`
    bad = harness.node.set_parameters([Parameter("controls", value="wheels")])[0]
    assert not bad.successful and "control set 'wheels'" in bad.reason
    ok = harness.node.set_parameters([Parameter("controls", value="report")])[0]
    assert ok.successful and harness.node.config.rrt.controls == control_set("report")
    # the report's generator needs L_max1 / theta_max1 as the upper bounds: set together
    bad = harness.node.set_parameters([Parameter("footstep_mode", value="report")])[0]
    assert not bad.successful and "L_max1 is the upper bound" in bad.reason
    ok = harness.node.set_parameters_atomically([
        Parameter("footstep_mode", value="report"), Parameter("step_max1_m", value=0.08),
        Parameter("step_max2_m", value=0.06), Parameter("turn_max1_rad", value=0.35),
        Parameter("turn_max2_rad", value=0.2)])
    assert ok.successful and harness.node.config.footsteps.mode == "report"
