"""The replan policy without rclpy: every transition pinned by a hand-written event sequence,
and a property test that no event sequence makes it plan without a goal or loop."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_common.types import Pose2D
from ntuhr_planning.replan import (
    FIRST_POSE,
    MAP_CHANGED,
    NEW_GOAL,
    ROBOT_STOPPED,
    Arrived,
    Failed,
    Job,
    Keep,
    Plan,
    Published,
    ReplanPolicy,
    ReplanState,
    Resend,
    Skip,
    Wait,
    Withdraw,
)

START, GOAL = Pose2D(0.5, 1.5, 0.0), Pose2D(2.5, 1.5, 0.0)
PATH = np.array([[0.5, 1.5, 0.0], [1.5, 1.5, 0.0], [2.5, 1.5, 0.0]])


def free(_path: np.ndarray) -> bool:
    return True


def blocked(_path: np.ndarray) -> bool:
    return False


def stand(s: ReplanState, pose: Pose2D = START, n: int | None = None) -> None:
    for _ in range(n or s.policy.still_samples):
        s.odom(pose, 0.0, 0.0)


def job(s: ReplanState) -> Job:
    taken = s.take()
    assert isinstance(taken, Job), taken
    return taken


def following(policy: ReplanPolicy | None = None) -> ReplanState:
    """A state with a published plan START -> GOAL (plan 1, asked for by the goal)."""
    s = ReplanState(policy)
    s.map_changed()
    s.odom(START, 0.0, 0.0)
    s.goal(GOAL)
    j = job(s)
    assert s.review(j, free) == Plan(NEW_GOAL)
    assert s.planned(j, PATH, GOAL, NEW_GOAL) == Published(NEW_GOAL, replan=False)
    assert s.phase == "following" and s.plan_index == 1
    return s


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [("arrival_tolerance_m", -0.1, "arrival_tolerance_m -0.1"), ("still_speed_mps", float("nan"), "still_speed_mps nan"),
     ("still_samples", 0, "still_samples 0"), ("still_samples", 2.5, "still_samples 2.5"),
     ("walked_m", -1.0, "walked_m -1.0")],
)
def test_the_policy_checks_itself(field: str, value: float, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ReplanPolicy(**{field: value})


def test_nothing_is_planned_without_a_goal() -> None:
    s = ReplanState()
    assert s.map_changed() is False
    s.odom(START, 0.0, 0.0)
    assert s.pending is None and s.take() is None and s.phase == "idle"


def test_a_goal_waits_for_the_map_then_for_the_pose() -> None:
    s = ReplanState()
    s.goal(GOAL)
    assert s.take() == Wait("cannot plan: no /map received yet", "skipped_plans")
    assert s.map_changed() is True
    assert s.take() == Wait("goal received; waiting for the robot pose on /odom")
    assert s.phase == "waiting"
    s.odom(START, 0.0, 0.0)  # the first pose asks for the plan
    j = job(s)
    assert (j.reason, j.goal, j.start, j.plan_index, j.active_path) == (FIRST_POSE, GOAL, START, 3, None)


def test_plan_indices_count_every_request_taken() -> None:
    s = following()
    s.goal(Pose2D(1.0, 1.0, 0.0))
    s.goal(GOAL)  # the first of the two is superseded before the worker takes it
    assert job(s).plan_index == 2


def test_a_new_goal_while_walking_stops_first_then_plans_from_standing() -> None:
    s = following()
    s.odom(Pose2D(0.6, 1.5, 0.0), 0.1, 0.0)  # walking
    goal2 = Pose2D(0.5, 0.5, 1.57)
    s.goal(goal2)
    j = job(s)
    assert s.review(j, free) == Withdraw("new goal: stopping to plan again from standing")
    assert s.active_path is None and s.phase == "stopping" and s.pending is None
    s.new_reader()
    assert s.odom(START, 0.0, 0.0) is None  # nothing out to send again
    stand(s, n=s.policy.still_samples - 2)
    assert s.pending is None  # not still long enough yet
    s.odom(START, 0.0, 0.0)
    assert s.pending == ROBOT_STOPPED
    j = job(s)
    assert s.review(j, free) == Plan("new goal (planned from standing)")
    assert s.planned(j, PATH, goal2, "new goal (planned from standing)") == Published(
        "new goal (planned from standing)", replan=False)
    assert s.stop_cause == ""


def test_a_request_while_stopping_is_skipped() -> None:
    s = following()
    s.odom(START, 0.1, 0.0)
    s.goal(GOAL)
    assert isinstance(s.review(job(s), free), Withdraw)
    s.map_changed()
    assert s.review(job(s), free) == Skip()
    assert s.phase == "stopping"


def test_a_robot_already_standing_plans_at_once_after_the_stop() -> None:
    s = following()
    stand(s)  # its plan was done walking, or never started
    s.goal(GOAL)
    assert s.review(job(s), free) == Withdraw("new goal: stopping to plan again from standing")
    assert s.pending == ROBOT_STOPPED and not s.awaiting_stop
    j = job(s)
    assert s.review(j, free) == Plan("new goal (planned from standing)")
    # the same goal again: a replan
    assert s.planned(j, PATH, GOAL, "x") == Published("x", replan=True)


def test_a_map_that_leaves_the_path_free_keeps_the_plan() -> None:
    s = following()
    s.map_changed()
    assert s.review(job(s), free) == Keep("map updated; the current plan is still collision-free")
    assert s.phase == "following" and s.active_path is not None


def test_a_map_that_blocks_the_path_stops_and_replans_with_that_reason() -> None:
    s = following()
    s.odom(START, 0.1, 0.0)
    s.map_changed()
    assert s.review(job(s), blocked) == Withdraw("map changed: stopping to plan again from standing")
    stand(s)
    j = job(s)
    why = "map changed: the updated map blocks the current plan (planned from standing)"
    assert s.review(j, blocked) == Plan(why)
    assert s.planned(j, PATH, GOAL, why).replan is True


def test_without_stop_to_replan_a_blocked_plan_is_replaced_at_once() -> None:
    s = following(ReplanPolicy(stop_to_replan=False))
    s.map_changed()
    assert s.review(job(s), blocked) == Plan("map changed: the updated map blocks the current plan",
                                             "the updated map blocks the current plan: replanning")


def test_without_replan_when_invalid_only_every_map_replans() -> None:
    s = following(ReplanPolicy(replan_when_invalid_only=False, stop_to_replan=False))
    s.map_changed()
    assert s.review(job(s), free) == Plan(MAP_CHANGED)


def test_no_plan_withdraws_the_current_one_and_keeps_the_goal() -> None:
    s = following(ReplanPolicy(stop_to_replan=False))
    s.map_changed()
    j = job(s)
    assert isinstance(s.review(j, blocked), Plan)
    failed = s.failed(j, "no path")
    assert failed == Failed(Withdraw("the current plan is blocked and no new one was found (no path)"))
    assert s.active_path is None and s.goal_pose == GOAL and s.phase == "failed"
    assert s.status()["failure"] == "no path"
    s.map_changed()  # the next map tries again
    assert s.phase == "planning" and job(s).reason == MAP_CHANGED


def test_a_failure_without_a_plan_withdraws_nothing() -> None:
    s = ReplanState()
    s.map_changed()
    s.odom(START, 0.0, 0.0)
    s.goal(GOAL)
    assert s.failed(job(s), "goal in an obstacle") == Failed(None)


def test_a_superseded_result_is_dropped() -> None:
    s = following()
    s.map_changed()
    j = job(s)
    s.goal(Pose2D(1.0, 1.0, 0.0))
    assert s.superseded(j)
    assert s.planned(j, PATH, GOAL, MAP_CHANGED) is None
    assert s.failed(j, "timeout") is None
    assert s.plan_index == 1  # the plan the robot is on


def test_the_goal_is_reached_at_the_goal_or_at_the_moved_target() -> None:
    s = following()
    s.odom(Pose2D(2.47, 1.52, 0.0), 0.1, 0.0)
    assert s.phase == "reached" and s.goal_pose is None and s.active_path is None
    assert s.status() == {"phase": "reached", "goal": None, "reached": [2.5, 1.5, 0.0], "plan_index": None}
    s.map_changed()  # nothing left to plan for
    assert s.take() is None

    s = ReplanState(ReplanPolicy(arrival_tolerance_m=0.01))
    s.map_changed()
    s.odom(START, 0.0, 0.0)
    s.goal(GOAL)
    j = job(s)
    s.review(j, free)
    moved = Pose2D(2.45, 1.5, 0.0)  # the plan ends at a free point near the blocked goal
    s.planned(j, PATH, moved, NEW_GOAL)
    assert s.odom(Pose2D(2.45, 1.5, 0.0), 0.0, 0.0) == Arrived(GOAL, Pose2D(2.45, 1.5, 0.0))


def test_no_arrival_without_a_plan() -> None:
    s = ReplanState()
    s.map_changed()
    s.odom(START, 0.0, 0.0)
    s.goal(Pose2D(0.52, 1.5, 0.0))
    assert s.odom(START, 0.0, 0.0) is None and s.phase == "planning"


def test_a_goal_reached_then_sent_again_is_a_new_goal() -> None:
    s = following()
    s.odom(GOAL, 0.0, 0.0)
    s.goal(GOAL)
    assert s.reached is None and s.phase == "planning"
    j = job(s)
    assert s.review(j, free) == Plan(NEW_GOAL)
    assert s.planned(j, PATH, GOAL, NEW_GOAL).replan is False


def test_a_time_jump_withdraws_the_plan_and_the_next_pose_plans_again() -> None:
    s = following()
    s.odom(START, 0.1, 0.0)
    s.goal(GOAL)
    s.review(job(s), free)  # stopping
    s.goal(GOAL)
    assert s.time_jump() is None  # the plan was withdrawn already: nothing to withdraw
    assert not s.awaiting_stop and s.pose is None
    s = following()
    assert s.time_jump() == Withdraw("time jumped back")
    assert s.active_path is None and s.pose is None
    s.take()
    s.odom(START, 0.0, 0.0)
    assert s.pending == FIRST_POSE


def test_a_new_reader_gets_the_plan_on_the_next_pose_only_while_nobody_walks_it() -> None:
    s = following()
    stand(s)
    s.new_reader()
    assert s.odom(Pose2D(START.x + 0.01, START.y, 0.0), 0.2, 0.0) == Resend()  # a noisy twist, the robot standing
    assert s.odom(START, 0.0, 0.0) is None  # once per new reader
    s.odom(Pose2D(START.x, START.y + 0.03, 0.0), 0.05, 0.0)  # the first weight shift
    s.new_reader()
    assert s.odom(START, 0.0, 0.0) is None  # it was walked: a walker on it would start it again


def test_a_restarted_simulation_is_not_sent_the_old_runs_plan() -> None:
    s = following()
    stand(s)
    s.new_reader()  # the restarted simulation's subscription, before its first pose
    assert s.time_jump() == Withdraw("time jumped back")  # that first pose's stamp
    assert s.odom(START, 0.0, 0.0) is None and s.pending == FIRST_POSE


# ---------------------------------------------------------------------- property

EVENTS = st.one_of(
    st.tuples(st.just("goal"), st.sampled_from([GOAL, Pose2D(1.0, 0.5, 0.0), START])),
    st.tuples(st.just("map"), st.booleans()),  # the map leaves the path free or not
    st.tuples(st.just("odom"), st.sampled_from([START, Pose2D(1.5, 1.5, 0.0), GOAL]), st.sampled_from([0.0, 0.0, 0.2])),
    st.tuples(st.just("jump")),
    st.tuples(st.just("reader")),
)
#: the robot on its first plan, as every run starts
PROLOGUE = [("map", True), ("odom", START, 0.0), ("goal", GOAL)]


def _work(s: ReplanState, free_path: bool, outcome: str) -> int:
    """Run the worker until nothing is pending; returns how many requests it took."""
    taken = 0
    while s.pending is not None:
        taken += 1
        assert taken <= 3, "the policy keeps asking for plans without a new event"
        j = s.take()
        if not isinstance(j, Job):
            continue
        assert j.goal is not None and j.start is not None and s.has_map  # never plans without its inputs
        verdict = s.review(j, lambda _p: free_path)
        if isinstance(verdict, Plan):
            if outcome == "ok":
                assert s.planned(j, PATH, j.goal, verdict.reason) is not None
            else:
                s.failed(j, "no path")
    return taken


@settings(max_examples=300)
@given(st.lists(st.tuples(EVENTS, st.sampled_from(["ok", "ok", "fail", "later"])), max_size=30),
       st.booleans(), st.booleans())
def test_no_event_sequence_plans_without_a_goal_or_loops(events, stop_to_replan: bool, invalid_only: bool) -> None:
    """After each event the worker runs (its plan found or not) or runs later."""
    s = ReplanState(ReplanPolicy(stop_to_replan=stop_to_replan, replan_when_invalid_only=invalid_only, still_samples=2))
    free_path = True
    for event, outcome in [(e, "ok") for e in PROLOGUE] + events:
        kind = event[0]
        if kind == "goal":
            s.goal(event[1])
        elif kind == "map":
            free_path = event[1]
            s.map_changed()
        elif kind == "odom":
            if s.odom(event[1], event[2], 0.0) == Resend():
                assert s.active_path is not None and not s.moved_since_plan
        elif kind == "jump":
            s.time_jump()
        else:
            s.new_reader()
        if outcome != "later":
            _work(s, free_path, outcome)
        assert s.goal_pose is not None or s.active_path is None  # no plan out for a goal done
        assert not (s.awaiting_stop and s.active_path is not None)  # a stop withdrew the plan
        assert s.phase in ("idle", "reached", "waiting", "planning", "stopping", "following", "failed")
    # once the robot stands and the worker is done, nothing is pending and no stop waits
    for _ in range(3):
        s.odom(s.pose or START, 0.0, 0.0)
    _work(s, free_path, "ok")
    _work(s, free_path, "ok")
    assert s.pending is None and not s.awaiting_stop
