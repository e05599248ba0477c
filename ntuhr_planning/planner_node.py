"""The planner node: ``/map`` + ``/odom`` + ``/goal_pose`` in, ``/plan`` + ``/footsteps`` out.

* subscribes ``/map`` (``nav_msgs/OccupancyGrid``, transient_local), ``/goal_pose``
  (``geometry_msgs/PoseStamped``, must be in the map frame) and ``/odom``
  (``nav_msgs/Odometry``: the robot's pose, the start of every plan);
* publishes ``/plan`` (``nav_msgs/Path``), ``/footsteps`` (the MarkerArray contract of
  :func:`ntuhr_bringup.conversions.footsteps_to_markers`), both latched, ``/planner/status``
  (latched ``std_msgs/String``, JSON: ``phase``, ``goal`` and ``reached`` as [x, y, yaw] in
  ``frame``, ``plan_index``; bringup reads it) and ``/diagnostics``.

When to plan, keep, withdraw or call a goal reached is the pure policy of
:mod:`ntuhr_planning.replan`; this node converts messages, feeds it events and acts its
decisions out. Planning runs in a worker thread with the ``time_limit_s`` deadline, so the
executor keeps serving; a new goal or a changed map supersedes (cancels) the plan in progress.

A reader of ``/footsteps`` that matches after the plan went out is sent it again on the next
``/odom`` while nobody walks it (the robot still within ``walked_m`` of its start; a restarted
simulation's first pose is a time jump, which withdraws the plan instead): the simulation subscribes
volatile, so a plan published before its subscription matched was lost and the robot never
walked. A plan being walked is not sent again (a walker would start it anew from its stance).
Every bad input (a goal outside the map or in an obstacle, NaN, an empty map, a frame
mismatch, no pose yet) becomes a ``/diagnostics`` status with the reason and a log line;
the node keeps running.

Plans are numbered: every planning request takes the next ``plan_index`` k, and plan k
draws from the random stream ``(seed, k)``. The ``/diagnostics`` values carry the last
published plan's ``plan_index`` and ``plan_reason`` (why it was made: ``new goal``,
``first robot pose``, ``map changed``, ...; a plan made after stopping the walk names what
stopped it, ``... (planned from standing)``), and, once the node has planned again for a
goal it already had a plan for, the ``replan_reason`` of the last such replan.

There is no localisation in the stack: the ``/odom`` pose is taken as the pose in the map
frame (``odom_is_map``, the simulator starts its odometry at the map pose).

Run: ``python -m ntuhr_planning.planner_node --ros-args --params-file planner.yaml``.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import threading
import time
from typing import Any

import cv2  # noqa: F401 - the C-space needs it: loaded at start, not on the first goal (0.1-0.2 s)
import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks, QoSPublisherMatchedInfo
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from ntuhr_bringup.conversions import (
    MessageError,
    footsteps_to_markers,
    occupancy_grid_to_map,
    pose_to_pose2d,
    poses_to_path,
    stamp_to_ns,
)
from ntuhr_bringup.runtime import (
    QOS_DEFAULT,
    QOS_LATCHED,
    Diagnostics,
    config_from_parameters,
    declare_parameters,
    float_range,
    int_range,
    run_node,
)
from ntuhr_bringup.validate import InputGuard, TimeJump, check_grid
from ntuhr_common.types import OccupancyMap, Pose2D
from ntuhr_description.feet import FootstepLimits

from .controls import control_set
from .errors import PlanningError
from .footsteps import with_stance_pair
from .planner import (
    FootstepPlan,
    FootstepPlanner,
    PlannerConfig,
    remaining_path_free,
    with_disc_free,
)
from .replan import (
    Arrived,
    Job,
    Keep,
    Plan,
    ReplanPolicy,
    ReplanState,
    Resend,
    Skip,
    Wait,
    Withdraw,
)
from .rrt import RRTConfig

PARAMETERS: dict[str, tuple[Any, str, dict]] = {
    "map_frame": ("map", "frame of /map and /goal_pose (plans are in it)", {"read_only": True}),
    "odom_is_map": (True, "take the /odom pose as the map-frame pose (no localisation)", {}),
    "metric": ("nf", "RRT DISTANCE: 'nf' (NF1, the report's) or 'l2'", {}),
    "time_limit_s": (2.0, "planning time limit per plan [s]", {"floating_point_range": float_range(0.01, 120.0)}),
    "seed": (0, "random seed; plan k uses the stream (seed, k)", {"integer_range": int_range(0, 2**31 - 1)}),
    "goal_bias": (-1.0, "probability of targeting the goal per RRT iteration [-]; < 0: the metric's default (nf 0.9, l2 0.1)",
                  {"floating_point_range": float_range(-1.0, 1.0)}),
    "goal_tolerance_m": (0.10, "a tree node this close to the goal ends the search [m]",
                         {"floating_point_range": float_range(0.001, 5.0)}),
    "random_control_probability": (0.0, "probability of a random-control extension (completeness option) [-]",
                                   {"floating_point_range": float_range(0.0, 1.0)}),
    "controls": ("robot", "control set U: 'robot' (the report's arcs and turning in place by +-pi/6, as `ntuhr plan`) or "
                          "'report' (the report's three arcs only)", {}),
    "turn_in_place": (True, "with controls 'robot': turning in place by +-pi/6 in U (false: the report's U)", {}),
    "footstep_mode": ("adapted", "footstep generator: 'adapted' (L_max2 / theta_max2 the upper bounds, equal pieces) or "
                                 "'report' (the report's scan; L_max1 / theta_max1 the upper bounds, docs/report.md)", {}),
    "footprint_radius_m": (0.12, "robot footprint radius for obstacle inflation [m]",
                           {"floating_point_range": float_range(0.0, 2.0)}),
    "goal_search_radius_m": (0.1, "a goal the map blocks is moved to the nearest free point within this "
                                  "(navfn's tolerance; a stray cell next to the goal does not refuse it) [m]; 0 = off",
                             {"floating_point_range": float_range(0.0, 2.0)}),
    "unknown_is_free": (False, "treat unknown map cells (-1) as free", {}),
    "clear_robot_footprint": (True, "plan on the map with the robot's own footprint free (an online map can show an "
                                    "obstacle under the robot)", {}),
    "arrival_tolerance_m": (0.10, "the robot within this of the goal has arrived: no more replanning [m]",
                            {"floating_point_range": float_range(0.0, 5.0)}),
    "stop_to_replan": (True, "replace a plan only from standing: stop the walk, wait until /odom is still, then plan "
                             "(a plan switched mid-step is the walk's riskiest moment)", {}),
    "replan_when_invalid_only": (True, "on a changed map keep the current plan while its remaining path stays "
                                       "collision-free", {}),
    "step_max1_m": (0.06, "L_max1: longest sub-step of an interpolated segment [m]",
                    {"floating_point_range": float_range(0.005, 0.5)}),
    "step_max2_m": (0.08, "L_max2: longest step kept whole [m]", {"floating_point_range": float_range(0.005, 0.5)}),
    "turn_max1_rad": (0.2, "theta_max1: largest sub-turn of an interpolated segment [rad]",
                      {"floating_point_range": float_range(0.01, 3.0)}),
    "turn_max2_rad": (0.35, "theta_max2: largest turn kept whole [rad]", {"floating_point_range": float_range(0.01, 3.0)}),
    "foot_separation_m": (0.08, "W: lateral distance between the sole centres [m]",
                          {"floating_point_range": float_range(0.01, 1.0)}),
    "sole_length_m": (0.10, "sole length [m]", {"floating_point_range": float_range(0.01, 1.0)}),
    "sole_width_m": (0.06, "sole width [m]", {"floating_point_range": float_range(0.01, 1.0)}),
    "max_map_cells": (4_000_000, "largest /map accepted, width x height [cells]; a larger one is refused and the old "
                                 "map kept", {"integer_range": int_range(1, 100_000_000)}),
    "min_map_resolution_m": (0.005, "finest /map resolution accepted [m/cell]; a finer one is refused and the old map kept",
                             {"floating_point_range": float_range(1e-4, 1.0)}),
    "max_inflation_cells": (100, "largest footprint radius in cells of a /map (footprint_radius_m / resolution): the "
                                 "obstacle dilation kernel is 2 R + 1 cells wide; a map needing more is refused [cells]",
                            {"integer_range": int_range(1, 2000)}),
    "time_jump_tolerance_s": (1.0, "/odom stamps going back by more than this are a new time line (a restarted "
                                   "simulation, a looped bag): the plan is withdrawn and made again [s]",
                              {"floating_point_range": float_range(0.0, 3600.0)}),
}


def config_from(values: dict[str, Any]) -> PlannerConfig:
    """The core's config from parameter values; raises ValueError with the reason."""
    name = str(values["controls"])
    controls = control_set("report" if name == "robot" and not values["turn_in_place"] else name)
    goal_bias = None if float(values["goal_bias"]) < 0 else float(values["goal_bias"])
    rrt = config_from_parameters(RRTConfig, values, ("metric", "goal_tolerance_m", "random_control_probability"),
                                 controls=controls, goal_bias=goal_bias)
    footsteps = config_from_parameters(
        FootstepLimits, values, ("step_max1_m", "step_max2_m", "turn_max1_rad", "turn_max2_rad", "foot_separation_m",
                                 "sole_length_m", "sole_width_m"), renamed={"mode": "footstep_mode"})
    return config_from_parameters(PlannerConfig, values, ("footprint_radius_m", "unknown_is_free",
                                                          "goal_search_radius_m"), rrt=rrt, footsteps=footsteps)


def policy_from(values: dict[str, Any]) -> ReplanPolicy:
    """The replan policy from parameter values; raises ValueError with the reason."""
    return config_from_parameters(ReplanPolicy, values, ("arrival_tolerance_m", "stop_to_replan",
                                                         "replan_when_invalid_only"))


class PlannerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(kwargs.pop("node_name", "ntuhr_planner"), **kwargs)
        self._values = declare_parameters(self, PARAMETERS)
        self.config = config_from(self._values)  # bad parameters: ValueError, run_node exits 2
        self.map_frame = str(self._values["map_frame"])
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.diag = Diagnostics(self, "planner")
        self.guard = InputGuard(self, self.diag, level="error")
        self._time = TimeJump(float(self._values["time_jump_tolerance_s"]))
        # the replan policy's state; every access under _lock. Lock order: _publish_lock, then
        # _lock (what is published and the state that says so change together)
        self._lock = threading.Condition()
        self._publish_lock = threading.Lock()
        self.state = ReplanState(policy_from(self._values))
        self._steps_msg: MarkerArray | None = None  # the last /footsteps published (sent again to a late reader)
        self._status_text = ""
        self.plan_pub = self.create_publisher(Path, "/plan", QOS_LATCHED)
        self.steps_pub = self.create_publisher(
            MarkerArray, "/footsteps", QOS_LATCHED,
            event_callbacks=PublisherEventCallbacks(matched=self._on_footsteps_matched))
        self.status_pub = self.create_publisher(String, "/planner/status", QOS_LATCHED)
        g = self.guard.guarded
        self.create_subscription(OccupancyGrid, "/map", g("/map", self._on_map, counter="rejected_maps"),
                                 QOS_LATCHED)
        self.create_subscription(PoseStamped, "/goal_pose", g("/goal_pose", self._on_goal, counter="rejected_goals"),
                                 QOS_DEFAULT)
        self.create_subscription(Odometry, "/odom", g("/odom", self._on_odom, counter="rejected_odom"), QOS_DEFAULT)

        self._map: OccupancyMap | None = None
        self._map_key = ""
        self._map_shape: tuple | None = None
        self._stop = False
        self._planner: FootstepPlanner | None = None
        self._planner_key: tuple | None = None
        self._worker = threading.Thread(target=self._work, name="planner-worker", daemon=True)
        self._worker.start()
        self.diag.warn("waiting for /map, /odom and /goal_pose")
        self._publish_status()

    # ------------------------------------------------------------------ inputs
    def _reject(self, reason: str, counter: str) -> None:
        if counter.startswith("rejected_"):  # a refused message: counted with every other one
            self.get_logger().warn(reason, throttle_duration_sec=2.0)
            self.diag.count(counter)
            self.diag.count("rejected_messages")
            self.diag.error(reason, last_rejected=reason)
            return
        self.get_logger().warn(reason)
        self.diag.count(counter)
        self.diag.error(reason)

    def _map_limits(self, msg: OccupancyGrid) -> None:
        """Refuse a map that would make the planner allocate or loop beyond its limits: the
        C-space dilation kernel and the robot's footprint disc grow as 1 / resolution^2."""
        v = self._values
        check_grid(msg, max_cells=int(v["max_map_cells"]), min_resolution_m=float(v["min_map_resolution_m"]))
        radius_cells = float(v["footprint_radius_m"]) / float(msg.info.resolution)
        if radius_cells > int(v["max_inflation_cells"]):
            raise MessageError(
                f"occupancy grid resolution {msg.info.resolution} m makes the {v['footprint_radius_m']} m footprint "
                f"{radius_cells:.0f} cells wide, more than max_inflation_cells {v['max_inflation_cells']}")

    def _on_map(self, msg: OccupancyGrid) -> None:
        try:
            self._map_limits(msg)
            omap = occupancy_grid_to_map(msg)
        except MessageError as exc:
            kept = " (the previous map is kept)" if self._map is not None else ""
            self.guard.reject("/map", f"{exc}{kept}", counter="rejected_maps", level="error")
            return
        if msg.header.frame_id and msg.header.frame_id != self.map_frame:
            self._reject(f"/map rejected: frame '{msg.header.frame_id}' is not '{self.map_frame}'", "rejected_maps")
            return
        if abs(omap.origin_yaw) > 1e-6:
            self._reject(f"/map rejected: origin yaw {omap.origin_yaw:.3f} rad is not 0 (unsupported)", "rejected_maps")
            return
        key = hashlib.sha1(
            np.ascontiguousarray(omap.data).tobytes()
            + np.array([omap.resolution, omap.origin_x, omap.origin_y, *omap.data.shape], dtype=np.float64).tobytes()
        ).hexdigest()
        with self._lock:
            if key == self._map_key:
                return  # the same map again (latched re-delivery): nothing to replan
            self._map, self._map_key = omap, key
            replan = self.state.map_changed()
            self._lock.notify_all()
        shape = (omap.width, omap.height, round(omap.resolution, 6), omap.origin_x, omap.origin_y)
        if shape != self._map_shape:
            self._map_shape = shape
            self.get_logger().info(f"map {omap.width}x{omap.height} at {omap.resolution:.3f} m/cell")
        if not replan:
            self.diag.ok(f"map {omap.width}x{omap.height} received; waiting for a goal")
        self._publish_status()

    def _on_odom(self, msg: Odometry) -> None:
        frame = msg.header.frame_id
        if frame != self.map_frame and not (self._values["odom_is_map"] and frame in ("odom", "")):
            self._reject(f"/odom rejected: frame '{frame}' is neither '{self.map_frame}' nor odom", "rejected_odom")
            return
        try:
            pose = pose_to_pose2d(msg.pose.pose)
        except (ValueError, MessageError) as exc:
            self._reject(f"/odom rejected: {exc}", "rejected_odom")
            return
        if self._time.update(stamp_to_ns(msg.header.stamp)):
            self._on_time_jump(msg)
        tw = msg.twist.twist
        with self._publish_lock:
            with self._lock:
                decision = self.state.odom(pose, math.hypot(tw.linear.x, tw.linear.y), tw.angular.z)
                self._lock.notify_all()
            if isinstance(decision, Resend) and self._steps_msg is not None:
                self.steps_pub.publish(self._steps_msg)
        if isinstance(decision, Resend):
            self.diag.count("plans_sent_again")
            self.get_logger().info("a new /footsteps reader: the current plan sent again")
        if isinstance(decision, Arrived):
            goal = decision.goal
            text = f"goal ({goal.x:.2f}, {goal.y:.2f}) reached: robot at ({pose.x:.2f}, {pose.y:.2f})"
            self.get_logger().info(text)
            self.diag.count("goals_reached")
            self.diag.ok(text)
        self._publish_status()

    def _on_time_jump(self, msg: Odometry) -> None:
        """Time went back (the simulation restarted, a looped bag): the plan belongs to the
        old run. Withdraw it, forget the stop in progress, and plan again for the goal."""
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._publish_lock:
            with self._lock:
                withdraw = self.state.time_jump()
                replan = self.state.goal_pose is not None
            if withdraw is not None:
                self._withdraw(f"time jumped back to {t:.3f} s on /odom")
        self.diag.count("time_jumps")
        text = f"time jumped back to {t:.3f} s on /odom: plan withdrawn" + ("; planning again" if replan else "")
        self.get_logger().warn(text)
        self.diag.warn(text)

    def _on_goal(self, msg: PoseStamped) -> None:
        if msg.header.frame_id != self.map_frame:
            self._reject(
                f"/goal_pose rejected: frame '{msg.header.frame_id}' is not '{self.map_frame}' (send goals in the map frame)",
                "rejected_goals",
            )
            return
        try:
            goal = pose_to_pose2d(msg.pose)
        except (ValueError, MessageError) as exc:
            self._reject(f"/goal_pose rejected: {exc}", "rejected_goals")
            return
        self.get_logger().info(f"goal ({goal.x:.2f}, {goal.y:.2f}, {goal.yaw:.2f})")
        with self._lock:
            self.state.goal(goal)
            self._lock.notify_all()
        self._publish_status()

    def _on_footsteps_matched(self, info: QoSPublisherMatchedInfo) -> None:
        """A new /footsteps reader: the next /odom sends it the plan nobody walks yet. A volatile
        reader (the simulation's) whose subscription matched after the plan went out has not
        got it."""
        if info.total_count_change <= 0:
            return  # a reader left
        with self._lock:
            self.state.new_reader()

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = dict(self._values)
        for p in params:
            if p.name not in values:
                continue
            values[p.name] = p.value
        try:
            config = config_from(values)
            policy = policy_from(values)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self._values = values
            self.config = config
            self.state.policy = policy
        return SetParametersResult(successful=True)

    def _publish_status(self) -> None:
        """``/planner/status`` (latched std_msgs/String, JSON): the policy's phase, the goal
        (x, y, yaw in ``frame``), the last goal reached, the published plan's index; sent when
        it changes. Bringup reads it to know the goal the planner has and when it was reached."""
        with self._lock:
            status = {**self.state.status(), "frame": self.map_frame}
        text = json.dumps(status, sort_keys=True)
        with self._publish_lock:
            if text == self._status_text:
                return
            self._status_text = text
            try:
                self.status_pub.publish(String(data=text))
            except Exception:  # the context shut down while the worker reports: nothing to tell
                pass

    # ------------------------------------------------------------------ worker
    def _work(self) -> None:
        from .planner import warm_up

        took = warm_up()  # a first plan on a 1 m room (compiled waves, RRT, footsteps): paid here, not on the first goal
        self.get_logger().info(f"planner warmed up in {took:.2f} s (numba kernels from the cache or compiled)")
        while True:
            with self._lock:
                while self.state.pending is None and not self._stop:
                    self._lock.wait()
                if self._stop:
                    return
                job = self.state.take()
                omap, key, config, values = self._map, self._map_key, self.config, dict(self._values)
            try:
                if isinstance(job, Wait):
                    if job.counter:
                        self._reject(job.reason, job.counter)
                    else:
                        self.diag.warn(job.reason)
                elif job is not None and omap is not None:
                    self._plan_once(job, omap, key, config, values)
            except Exception as exc:  # a bug must not kill the worker: report it
                self.get_logger().error(f"planner worker: {exc!r}")
                self.diag.error(f"internal error: {exc!r}")
            self._publish_status()

    def _planner_for(self, omap: OccupancyMap, key: str, start: Pose2D, config: PlannerConfig,
                     clear_footprint: bool) -> FootstepPlanner:
        """The planner (C-space and NF1 graph) of this map, with the robot's footprint free
        when ``clear_footprint``; kept while map, start cell and config stay the same."""
        full_key: tuple = (key,)
        if clear_footprint:
            omap = with_disc_free(omap, start.x, start.y, config.footprint_radius_m)
            full_key = (key, *omap.world_to_cell(start.x, start.y))
        if self._planner is None or self._planner_key != (full_key, config):
            self._planner = FootstepPlanner(omap, config)
            self._planner_key = (full_key, config)
        return self._planner

    def _plan_once(self, job: Job, omap: OccupancyMap, key: str, config: PlannerConfig,
                   values: dict[str, Any]) -> None:
        start = job.start
        planner = self._planner_for(omap, key, start, config, bool(values["clear_robot_footprint"]))
        with self._publish_lock:
            with self._lock:
                verdict = self.state.review(
                    job, lambda path: remaining_path_free(planner.cspace, path, (start.x, start.y)))
                self._lock.notify_all()
            if isinstance(verdict, Withdraw):
                self._withdraw(verdict.reason)
        if isinstance(verdict, (Skip, Withdraw)):
            return
        if isinstance(verdict, Keep):
            self.diag.count("plans_kept")
            self.diag.ok(verdict.reason)
            return
        assert isinstance(verdict, Plan)
        if verdict.note:
            self.get_logger().info(verdict.note)
        rng = np.random.default_rng([int(values["seed"]), job.plan_index])

        def superseded() -> bool:
            return self.state.superseded(job) or self._stop

        try:
            plan = planner.plan(start, job.goal, rng=rng, time_limit_s=float(values["time_limit_s"]),
                                clock=time.perf_counter, should_stop=superseded)
        except PlanningError as exc:
            with self._publish_lock:
                with self._lock:
                    failed = self.state.failed(job, str(exc))
                if failed is None:
                    return  # a newer request is queued; its result will speak
                self._reject(f"no plan: {exc}", "failed_plans")
                if failed.withdraw is not None:
                    self._withdraw(failed.withdraw.reason)
            return
        if self._stop:
            return
        self._publish_plan(job, plan, config, verdict.reason)

    def _publish_plan(self, job: Job, plan: FootstepPlan, config: PlannerConfig, reason: str) -> None:
        start, lim = job.start, config.footsteps
        now = self.get_clock().now().to_msg()
        path_msg = poses_to_path(plan.result.poses(), self.map_frame, now)
        steps_msg = footsteps_to_markers(with_stance_pair(plan.footsteps, (start.x, start.y, start.yaw), lim),
                                         frame_id=self.map_frame, stamp=now,
                                         sole_size=(lim.sole_length_m, lim.sole_width_m, 0.01))
        with self._publish_lock:
            with self._lock:
                published = self.state.planned(job, plan.result.path, plan.goal, reason)
                if published is not None:
                    self._steps_msg = steps_msg
            if published is None:
                return
            self.plan_pub.publish(path_msg)
            self.steps_pub.publish(steps_msg)
        r = plan.result
        self.diag.count("plans")
        reasons = {"plan_reason": reason, **({"replan_reason": reason} if published.replan else {})}
        if plan.goal_moved_m > 0:
            reasons["goal_moved_m"] = f"{plan.goal_moved_m:.3f}"
        self.diag.ok(
            f"plan: {len(plan.footsteps)} footsteps, {r.path_length_m:.2f} m in {r.planning_time_s:.3f} s",
            metric=r.metric, tree_size=r.tree_size, planning_time_s=f"{r.planning_time_s:.4f}",
            path_length_m=f"{r.path_length_m:.3f}", footsteps=len(plan.footsteps), plan_index=job.plan_index,
            **reasons,
        )
        self.get_logger().info(
            f"plan {job.plan_index}: {len(plan.footsteps)} footsteps, {r.path_length_m:.2f} m, "
            f"{r.tree_size} nodes, {r.planning_time_s * 1e3:.1f} ms"
        )

    def _withdraw(self, reason: str) -> None:
        """Publish the withdrawal the policy decided (the caller holds ``_publish_lock``): an
        empty /footsteps (DELETEALL only) stops the walk at the next safe point, an empty /plan
        clears it. The goal stays: the next map update tries again."""
        now = self.get_clock().now().to_msg()
        steps_msg = footsteps_to_markers([], frame_id=self.map_frame, stamp=now)
        with self._lock:
            self._steps_msg = steps_msg
        self.steps_pub.publish(steps_msg)
        self.plan_pub.publish(poses_to_path([], self.map_frame, now))
        self.diag.count("stops")
        self.get_logger().warn(f"stopping the robot: {reason}")
        self.diag.warn(f"stopped: {reason}")

    def shutdown(self) -> None:
        with self._lock:
            self._stop = True
            self._lock.notify_all()
        self._worker.join(timeout=5.0)

    def destroy_node(self) -> None:
        self.shutdown()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(PlannerNode, args)


if __name__ == "__main__":
    sys.exit(main())
