"""The planner node's replan policy: when to plan, keep a plan, withdraw it, or call a goal reached.

A pure state machine (no rclpy, no clock, no thread): the node feeds it events (a new goal, a
changed map, an ``/odom`` pose, a time jump, a new ``/footsteps`` reader) and the results of
the plans it computes, and acts out the decisions it returns. The node holds the lock.

The flow of one planning request:

1. an event asks for a plan (:meth:`ReplanState.goal`, :meth:`~ReplanState.map_changed`, the
   first pose, the robot standing after a stop); the request is numbered by its generation;
2. the worker takes it (:meth:`~ReplanState.take`): a :class:`Job` (goal, start, the current
   path and ``plan_index`` k, the random stream ``(seed, k)``), or a :class:`Wait` (no map or
   no pose yet);
3. the worker builds the C-space of its map and asks :meth:`~ReplanState.review`: :class:`Plan`
   (with the reason the status gives), :class:`Keep` (a changed map leaves the remaining path
   free), :class:`Withdraw` (stop the walk first; the plan follows from standing) or
   :class:`Skip` (a stop is under way);
4. it plans and reports :meth:`~ReplanState.planned` (a :class:`Published` to publish, or None:
   superseded) or :meth:`~ReplanState.failed` (a :class:`Failed`, which may withdraw the plan).

A plan made for a goal that already had one is a *replan*; a plan made after stopping the walk
names what stopped it, ``... (planned from standing)``. The robot within
``arrival_tolerance_m`` of the goal, or of the free point the plan moved it to, has
:class:`Arrived`: the goal is done and nothing is planned for it any more.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ntuhr_common.types import Pose2D

#: why a plan was asked for (the ``plan_reason`` of the plan that answers it)
NEW_GOAL = "new goal"
FIRST_POSE = "first robot pose"
MAP_CHANGED = "map changed"
ROBOT_STOPPED = "robot stopped"


@dataclass(frozen=True)
class ReplanPolicy:
    """How the planner node treats a plan it has published."""

    #: the robot within this of the goal has arrived: no more replanning [m]
    arrival_tolerance_m: float = 0.10
    #: replace a plan only from standing: withdraw it, wait until /odom is still, then plan
    stop_to_replan: bool = True
    #: on a changed map keep the current plan while its remaining path stays collision-free
    replan_when_invalid_only: bool = True
    #: /odom slower than this moves [m/s]
    still_speed_mps: float = 0.01
    #: /odom turning faster than this moves [rad/s]
    still_turn_rad_s: float = 0.02
    #: this many still /odom messages in a row: the robot stands [-]
    still_samples: int = 10
    #: the robot this far from where its plan started is walking it (a displacement, not a
    #: speed: a standing robot's estimated twist is noisy) [m]
    walked_m: float = 0.02

    def __post_init__(self) -> None:
        for name in ("arrival_tolerance_m", "still_speed_mps", "still_turn_rad_s", "walked_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} {value!r} must be a finite number >= 0")
        if int(self.still_samples) != self.still_samples or self.still_samples < 1:
            raise ValueError(f"still_samples {self.still_samples!r} must be an integer >= 1")


# ---------------------------------------------------------------------- what the worker gets


@dataclass(frozen=True)
class Job:
    """A planning request as the worker takes it."""

    generation: int  #: a newer request supersedes this one
    reason: str  #: why it was asked for (NEW_GOAL, MAP_CHANGED, ...)
    goal: Pose2D
    start: Pose2D
    plan_index: int  #: k: the plan draws from the random stream (seed, k)
    active_path: np.ndarray | None  #: the published plan's path when it was taken, (N, 3) [m, rad]


@dataclass(frozen=True)
class Wait:
    """Nothing can be planned yet: ``reason`` says what is missing. ``counter`` names the
    diagnostics counter it counts as ("" for none)."""

    reason: str
    counter: str = ""


@dataclass(frozen=True)
class Plan:
    """Plan now; ``reason`` is the ``plan_reason`` the published plan will carry, ``note`` a
    line worth logging ("" for none)."""

    reason: str
    note: str = ""


@dataclass(frozen=True)
class Keep:
    """The current plan stays (a changed map leaves its remaining path free)."""

    reason: str


@dataclass(frozen=True)
class Withdraw:
    """Withdraw the published plan (an empty ``/footsteps`` stops the walk); the goal stays."""

    reason: str


@dataclass(frozen=True)
class Skip:
    """Do nothing with this request (the walk is being stopped; a plan follows from standing)."""


@dataclass(frozen=True)
class Published:
    """Publish the plan; ``replan``: it replaces a plan made for the same goal."""

    reason: str
    replan: bool


@dataclass(frozen=True)
class Failed:
    """No plan was found; ``withdraw`` is the reason to withdraw the current plan, or None
    when there was none."""

    withdraw: Withdraw | None


@dataclass(frozen=True)
class Resend:
    """Send the current plan again (a new ``/footsteps`` reader matched since the last pose)."""


@dataclass(frozen=True)
class Arrived:
    """The robot at ``pose`` has reached ``goal``."""

    goal: Pose2D
    pose: Pose2D


Review = Plan | Keep | Withdraw | Skip


class ReplanState:
    """The planner's state between events: the goal, the pose, the plan the robot is on.

    Every method is quick and changes the state as the decision it returns says; the node
    calls them under its lock and acts the decision out (publishes, logs, reports). The node
    notifies its worker when :attr:`pending` is set.
    """

    def __init__(self, policy: ReplanPolicy | None = None) -> None:
        self.policy = policy or ReplanPolicy()
        self.goal_pose: Pose2D | None = None  #: the goal being planned for (None: none, or reached)
        self.pose: Pose2D | None = None  #: the latest robot pose (None: none since the start or a time jump)
        self.has_map = False
        self.generation = 0  #: bumped by every request: a plan in progress with an older one is moot
        self.pending: str | None = None  #: the reason of the request the worker has not taken yet
        self.plans = 0  #: requests taken (the last plan_index)
        self.active_path: np.ndarray | None = None  #: the published plan's path, (N, 3) [m, rad]
        self.plan_index: int | None = None  #: plan_index of the published plan (None: none yet)
        self.awaiting_stop = False  #: the walk was stopped to plan again: waiting for /odom to be still
        self.still_count = 0  #: still /odom messages in a row
        self.plan_start: Pose2D | None = None  #: where the published plan starts
        self.moved_since_plan = False  #: /odom left the plan's start (it is being walked)
        self.new_reader_seen = False  #: a /footsteps reader matched since the last pose
        self.planned_goal: Pose2D | None = None  #: the goal of the last published plan
        self.planned_target: Pose2D | None = None  #: where that plan ends (the goal, or a free point near it)
        self.stop_cause = ""  #: what stopped the walk to plan again
        self.reached: Pose2D | None = None  #: the last goal reached (None after a new goal)
        self.failure = ""  #: why the last plan for the goal failed ("" after a plan)

    # ------------------------------------------------------------------ events
    def _request(self, reason: str) -> None:
        self.generation += 1
        self.pending = reason

    def goal(self, goal: Pose2D) -> None:
        """A new goal (the same goal sent again is planned again too)."""
        self.goal_pose = goal
        self.reached = None
        self.failure = ""
        if goal != self.planned_goal:
            self.planned_target = None  # the last plan's end is not this goal's
        self._request(NEW_GOAL)

    def map_changed(self) -> bool:
        """A map different from the last one; True when that asks for a plan (there is a goal)."""
        self.has_map = True
        if self.goal_pose is None:
            return False
        self._request(MAP_CHANGED)
        return True

    def odom(self, pose: Pose2D, speed_mps: float, turn_rad_s: float) -> Arrived | Resend | None:
        """The robot at ``pose``, moving at ``speed_mps`` and turning at ``turn_rad_s``.
        (A time jump on this pose is :meth:`time_jump`, called first.)"""
        p = self.policy
        still = abs(speed_mps) < p.still_speed_mps and abs(turn_rad_s) < p.still_turn_rad_s
        self.still_count = self.still_count + 1 if still else 0
        start = self.plan_start
        if self.active_path is not None and start is not None and math.hypot(pose.x - start.x, pose.y - start.y) > p.walked_m:
            self.moved_since_plan = True
        if self.awaiting_stop and self.still_count >= p.still_samples:
            self.awaiting_stop = False
            if self.goal_pose is not None:
                self._request(ROBOT_STOPPED)
        first = self.pose is None
        self.pose = pose
        goal = self.goal_pose
        if goal is not None and self.active_path is not None:
            # at the goal, or at the free point the plan moved it to (goal_search_radius_m)
            targets = [t for t in (goal, self.planned_target) if t is not None]
            if any(math.hypot(t.x - pose.x, t.y - pose.y) <= p.arrival_tolerance_m for t in targets):
                self.goal_pose = None  # nothing left to plan for
                self.active_path = None
                self.plan_index = None
                self.planned_goal = None  # a goal sent again later is a new goal, not a replan
                self.planned_target = None
                self.reached = goal
                self.generation += 1  # a plan in progress is moot
                return Arrived(goal, pose)
        if first and goal is not None:
            self._request(FIRST_POSE)
        if self.new_reader_seen:
            self.new_reader_seen = False
            if self.active_path is not None and not self.moved_since_plan:
                return Resend()
        return None

    def time_jump(self) -> Withdraw | None:
        """Time went back (a restarted simulation, a looped bag): the plan belongs to the old
        run. The stop in progress is forgotten, the next pose is a first pose again (and plans
        again for the goal); a published plan is withdrawn."""
        self.awaiting_stop = False
        self.still_count = 0
        self.pose = None
        if self.active_path is None:
            return None
        return self._withdraw("time jumped back")

    def new_reader(self) -> None:
        """A new subscription matched ``/footsteps``. The next pose decides (:class:`Resend`):
        a plan nobody walks yet is sent again, so that a walker whose subscription matched
        after the plan went out gets it; a walker already on it would start it again from its
        first step. The next pose, not now: a restarted simulation matches before its first
        pose shows the time jump, and the plan of the old run must not reach it."""
        self.new_reader_seen = True

    def _withdraw(self, reason: str) -> Withdraw:
        self.active_path = None
        self.plan_index = None
        return Withdraw(reason)

    # ------------------------------------------------------------------ the worker
    def take(self) -> Job | Wait | None:
        """The pending request, taken: a Job to plan, a Wait (what is missing), or None
        (nothing pending, or no goal left)."""
        if self.pending is None:
            return None
        reason, self.pending = self.pending, None
        self.plans += 1
        if self.goal_pose is None:
            return None
        if not self.has_map:
            return Wait("cannot plan: no /map received yet", "skipped_plans")
        if self.pose is None:
            return Wait("goal received; waiting for the robot pose on /odom")
        return Job(self.generation, reason, self.goal_pose, self.pose, self.plans, self.active_path)

    def superseded(self, job: Job) -> bool:
        return job.generation != self.generation

    def review(self, job: Job, path_free: Callable[[np.ndarray], bool]) -> Review:
        """What to do with ``job`` before planning. ``path_free(path)``: True when the map of
        this job leaves ``path`` collision-free from the robot's position on."""
        if self.awaiting_stop and job.reason != ROBOT_STOPPED:
            return Skip()  # the walk is being stopped; the plan follows once the robot stands
        cause = job.reason
        if job.reason == ROBOT_STOPPED and self.stop_cause:
            cause = f"{self.stop_cause} (planned from standing)"
        note = ""
        p = self.policy
        if job.reason == MAP_CHANGED and job.active_path is not None and p.replan_when_invalid_only:
            if path_free(job.active_path):
                return Keep("map updated; the current plan is still collision-free")
            note = "the updated map blocks the current plan: replanning"
            cause = "map changed: the updated map blocks the current plan"
        if job.active_path is not None and p.stop_to_replan and job.reason != ROBOT_STOPPED:
            self.stop_cause = cause
            withdraw = self._withdraw(f"{job.reason}: stopping to plan again from standing")
            if self.still_count >= p.still_samples:  # already standing (its plan was done): no wait
                self._request(ROBOT_STOPPED)
            else:
                self.awaiting_stop = True
            return withdraw
        return Plan(cause, note)

    def planned(self, job: Job, path: np.ndarray, target: Pose2D | None, reason: str) -> Published | None:
        """The plan for ``job`` (its path, (N, 3) [m, rad], ending at ``target``: the goal or
        the free point it was moved to): publish it, or None when a newer request superseded it."""
        if self.superseded(job):
            return None
        replan = self.planned_goal is not None and self.planned_goal == job.goal
        self.active_path = np.asarray(path)
        self.plan_index = job.plan_index
        self.plan_start = job.start
        self.moved_since_plan = False
        self.planned_goal = job.goal
        self.planned_target = target or job.goal
        self.stop_cause = ""
        self.failure = ""
        return Published(reason, replan)

    def failed(self, job: Job, error: str) -> Failed | None:
        """No plan for ``job`` (``error`` says why), or None when it was superseded anyway."""
        if self.superseded(job):
            return None  # a newer request is queued; its result will speak
        self.failure = error
        if job.active_path is None or self.active_path is None:
            return Failed(None)
        return Failed(self._withdraw(f"the current plan is blocked and no new one was found ({error})"))

    # ------------------------------------------------------------------ status
    @property
    def phase(self) -> str:
        """``idle`` (no goal), ``reached``, ``waiting`` (a goal, no map or pose yet),
        ``planning``, ``stopping`` (to plan again from standing), ``following`` (a plan is out),
        ``failed`` (no plan for the goal; the next map update or goal tries again)."""
        if self.goal_pose is None:
            return "reached" if self.reached is not None else "idle"
        if self.awaiting_stop:
            return "stopping"
        if self.active_path is not None:
            return "following"
        if not self.has_map or self.pose is None:
            return "waiting"
        if self.failure and self.pending is None:
            return "failed"
        return "planning"

    def status(self) -> dict[str, object]:
        """The state in plain values (for a JSON status): phase, goal, reached goal, plan_index."""
        def xyyaw(p: Pose2D | None) -> list[float] | None:
            return None if p is None else [round(p.x, 4), round(p.y, 4), round(p.yaw, 4)]

        out: dict[str, object] = {"phase": self.phase, "goal": xyyaw(self.goal_pose),
                                  "reached": xyyaw(self.reached), "plan_index": self.plan_index}
        if self.failure and self.goal_pose is not None:
            out["failure"] = self.failure
        return out
