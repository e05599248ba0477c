"""The planner node: ``/map`` + ``/odom`` + ``/goal_pose`` in, ``/plan`` + ``/footsteps`` out.

* subscribes ``/map`` (``nav_msgs/OccupancyGrid``, transient_local), ``/goal_pose``
  (``geometry_msgs/PoseStamped``, must be in the map frame) and ``/odom``
  (``nav_msgs/Odometry``: the robot's pose, the start of every plan);
* publishes ``/plan`` (``nav_msgs/Path``), ``/footsteps`` (the MarkerArray contract of
  :func:`ntuhr_bringup.conversions.footsteps_to_markers`) and ``/diagnostics``.

Planning runs in a worker thread with the ``time_limit_s`` deadline, so the executor keeps
serving; a new goal or a changed map supersedes (cancels) the plan in progress and replans.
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

Run: ``python -m ntuhr_planning.node --ros-args --params-file planner.yaml``.
"""

from __future__ import annotations

import hashlib
import math
import sys
import threading
import time
from typing import Any

import cv2  # noqa: F401 - the C-space needs it: loaded at start, not on the first goal (0.1-0.2 s)
import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from visualization_msgs.msg import MarkerArray

from ntuhr_bringup.conversions import (
    MessageError,
    footsteps_to_markers,
    occupancy_grid_to_map,
    pose_to_pose2d,
    poses_to_path,
    stamp_to_ns,
)
from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED, Diagnostics, LatestWorker, run_node
from ntuhr_bringup.validate import InputGuard, TimeJump, check_grid
from ntuhr_common.types import OccupancyMap, Pose2D
from ntuhr_description.feet import FootstepLimits

from .controls import control_set
from .errors import PlanningError
from .footsteps import with_stance_pair
from .planner import FootstepPlanner, PlannerConfig, remaining_path_free, with_disc_free
from .rrt import RRTConfig


def _float(desc: str, lo: float, hi: float, *, read_only: bool = False) -> ParameterDescriptor:
    return ParameterDescriptor(
        description=desc,
        floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)],
        read_only=read_only,
    )


PARAMETERS: dict[str, tuple[Any, ParameterDescriptor]] = {
    "map_frame": ("map", ParameterDescriptor(description="frame of /map and /goal_pose (plans are in it)", read_only=True)),
    "odom_is_map": (True, ParameterDescriptor(description="take the /odom pose as the map-frame pose (no localisation)")),
    "metric": ("nf", ParameterDescriptor(description="RRT DISTANCE: 'nf' (NF1, the report's) or 'l2'")),
    "time_limit_s": (2.0, _float("planning time limit per plan [s]", 0.01, 120.0)),
    "seed": (0, ParameterDescriptor(description="random seed; plan k uses the stream (seed, k)",
                                    integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1, step=1)])),
    "goal_bias": (-1.0, _float("probability of targeting the goal per RRT iteration [-]; < 0: the metric's default (nf 0.9, l2 0.1)", -1.0, 1.0)),
    "goal_tolerance_m": (0.10, _float("a tree node this close to the goal ends the search [m]", 0.001, 5.0)),
    "random_control_probability": (0.0, _float("probability of a random-control extension (completeness option) [-]", 0.0, 1.0)),
    "controls": ("robot", ParameterDescriptor(
        description="control set U: 'robot' (the report's arcs and turning in place by +-pi/6, as `ntuhr plan`) or 'report' "
                    "(the report's three arcs only)")),
    "turn_in_place": (True, ParameterDescriptor(
        description="with controls 'robot': turning in place by +-pi/6 in U (false: the report's U)")),
    "footstep_mode": ("adapted", ParameterDescriptor(
        description="footstep generator: 'adapted' (L_max2 / theta_max2 the upper bounds, equal pieces) or 'report' "
                    "(the report's scan; L_max1 / theta_max1 the upper bounds, docs/report.md)")),
    "footprint_radius_m": (0.12, _float("robot footprint radius for obstacle inflation [m]", 0.0, 2.0)),
    "goal_search_radius_m": (0.1, _float("a goal the map blocks is moved to the nearest free point within this "
                                         "(navfn's tolerance; a stray cell next to the goal does not refuse it) [m]; 0 = off",
                                         0.0, 2.0)),
    "unknown_is_free": (False, ParameterDescriptor(description="treat unknown map cells (-1) as free")),
    "clear_robot_footprint": (True, ParameterDescriptor(
        description="plan on the map with the robot's own footprint free (an online map can show an obstacle under the robot)")),
    "arrival_tolerance_m": (0.10, _float("the robot within this of the goal has arrived: no more replanning [m]", 0.0, 5.0)),
    "stop_to_replan": (True, ParameterDescriptor(
        description="replace a plan only from standing: stop the walk, wait until /odom is still, then plan (a plan switched mid-step is the walk's riskiest moment)")),
    "replan_when_invalid_only": (True, ParameterDescriptor(
        description="on a changed map keep the current plan while its remaining path stays collision-free")),
    "step_max1_m": (0.06, _float("L_max1: longest sub-step of an interpolated segment [m]", 0.005, 0.5)),
    "step_max2_m": (0.08, _float("L_max2: longest step kept whole [m]", 0.005, 0.5)),
    "turn_max1_rad": (0.2, _float("theta_max1: largest sub-turn of an interpolated segment [rad]", 0.01, 3.0)),
    "turn_max2_rad": (0.35, _float("theta_max2: largest turn kept whole [rad]", 0.01, 3.0)),
    "foot_separation_m": (0.08, _float("W: lateral distance between the sole centres [m]", 0.01, 1.0)),
    "sole_length_m": (0.10, _float("sole length [m]", 0.01, 1.0)),
    "sole_width_m": (0.06, _float("sole width [m]", 0.01, 1.0)),
    "max_map_cells": (4_000_000, ParameterDescriptor(
        description="largest /map accepted, width x height [cells]; a larger one is refused and the old map kept",
        integer_range=[IntegerRange(from_value=1, to_value=100_000_000, step=1)])),
    "min_map_resolution_m": (0.005, _float("finest /map resolution accepted [m/cell]; a finer one is refused "
                                           "and the old map kept", 1e-4, 1.0)),
    "max_inflation_cells": (100, ParameterDescriptor(
        description="largest footprint radius in cells of a /map (footprint_radius_m / resolution): the obstacle "
                    "dilation kernel is 2 R + 1 cells wide; a map needing more is refused [cells]",
        integer_range=[IntegerRange(from_value=1, to_value=2000, step=1)])),
    "time_jump_tolerance_s": (1.0, _float("/odom stamps going back by more than this are a new time line (a "
                                          "restarted simulation, a looped bag): the plan is withdrawn and made "
                                          "again [s]", 0.0, 3600.0)),
}


def config_from(values: dict[str, Any]) -> PlannerConfig:
    """The core's config from parameter values; raises ValueError with the reason."""
    name = str(values["controls"])
    controls = control_set("report" if name == "robot" and not values["turn_in_place"] else name)
    return PlannerConfig(
        footprint_radius_m=float(values["footprint_radius_m"]),
        unknown_is_free=bool(values["unknown_is_free"]),
        goal_search_radius_m=float(values["goal_search_radius_m"]),
        rrt=RRTConfig(
            metric=str(values["metric"]),  # type: ignore[arg-type]
            controls=controls,
            goal_bias=None if float(values["goal_bias"]) < 0 else float(values["goal_bias"]),
            goal_tolerance_m=float(values["goal_tolerance_m"]),
            random_control_probability=float(values["random_control_probability"]),
        ),
        footsteps=FootstepLimits(
            step_max1_m=float(values["step_max1_m"]),
            step_max2_m=float(values["step_max2_m"]),
            turn_max1_rad=float(values["turn_max1_rad"]),
            turn_max2_rad=float(values["turn_max2_rad"]),
            foot_separation_m=float(values["foot_separation_m"]),
            sole_length_m=float(values["sole_length_m"]),
            sole_width_m=float(values["sole_width_m"]),
            mode=str(values["footstep_mode"]),  # type: ignore[arg-type]
        ),
    )


class PlannerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(kwargs.pop("node_name", "ntuhr_planner"), **kwargs)
        for name, (default, desc) in PARAMETERS.items():
            self.declare_parameter(name, default, desc)
        self._values = {name: self.get_parameter(name).value for name in PARAMETERS}
        self.config = config_from(self._values)  # bad parameters: ValueError, run_node exits 2
        self.map_frame = str(self._values["map_frame"])
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.diag = Diagnostics(self, "planner")
        self.guard = InputGuard(self, self.diag, level="error")
        self._time = TimeJump(float(self._values["time_jump_tolerance_s"]))
        self.plan_pub = self.create_publisher(Path, "/plan", QOS_LATCHED)
        self.steps_pub = self.create_publisher(MarkerArray, "/footsteps", QOS_LATCHED)
        g = self.guard.guarded
        self.create_subscription(OccupancyGrid, "/map", g("/map", self._on_map, counter="rejected_maps"),
                                 QOS_LATCHED)
        self.create_subscription(PoseStamped, "/goal_pose", g("/goal_pose", self._on_goal, counter="rejected_goals"),
                                 QOS_DEFAULT)
        self.create_subscription(Odometry, "/odom", g("/odom", self._on_odom, counter="rejected_odom"), QOS_DEFAULT)

        self._lock = threading.Condition()
        self._map: OccupancyMap | None = None
        self._map_key = ""
        self._pose: Pose2D | None = None
        self._goal: Pose2D | None = None
        self._generation = 0  # bumped by every request: a running plan with an older one stops
        self._plans = 0
        self._stop = False
        self._planner: FootstepPlanner | None = None
        self._planner_key: tuple | None = None
        self._active_path: np.ndarray | None = None  # the published plan's path, (N, 3) [m, rad]
        self._awaiting_stop = False  # stopped the walk to replan; waiting for /odom to be still
        self._still_count = 0
        self._map_shape: tuple | None = None
        self._planned_goal: Pose2D | None = None  # the goal of the last published plan
        self._planned_target: Pose2D | None = None  # where that plan ends (the goal, or a free point near it)
        self._stop_cause = ""  # why the walk was stopped to plan again (worker thread only)
        self._worker: LatestWorker[str] = LatestWorker(self._work, name="planner-worker", on_start=self._warm_up,
                                                       on_error=self._internal_error)
        self.diag.warn("waiting for /map, /odom and /goal_pose")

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
            replan = self._goal is not None
        shape = (omap.width, omap.height, round(omap.resolution, 6), omap.origin_x, omap.origin_y)
        if shape != self._map_shape:
            self._map_shape = shape
            self.get_logger().info(f"map {omap.width}x{omap.height} at {omap.resolution:.3f} m/cell")
        if replan:
            self._request("map changed")
        else:
            self.diag.ok(f"map {omap.width}x{omap.height} received; waiting for a goal")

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
        still = math.hypot(tw.linear.x, tw.linear.y) < 0.01 and abs(tw.angular.z) < 0.02
        resume = False
        with self._lock:
            self._still_count = self._still_count + 1 if still else 0
            if self._awaiting_stop and self._still_count >= 10:
                self._awaiting_stop = False
                resume = self._goal is not None
        if resume:
            self._request("robot stopped")
        with self._lock:
            first = self._pose is None
            self._pose = pose
            waiting = first and self._goal is not None
            goal = self._goal
            tol = float(self._values["arrival_tolerance_m"])
            # at the goal, or at the free point the plan moved it to (goal_search_radius_m)
            targets = [t for t in (goal, self._planned_target) if t is not None and goal is not None]
            arrived = (
                self._active_path is not None
                and any(math.hypot(t.x - pose.x, t.y - pose.y) <= tol for t in targets)
            )
            if arrived:
                self._goal = None  # nothing left to plan for
                self._active_path = None
                self._planned_goal = None  # a goal sent again later is a new goal, not a replan
                self._planned_target = None
                self._generation += 1  # a plan in progress is moot
        if arrived:
            msg = f"goal ({goal.x:.2f}, {goal.y:.2f}) reached: robot at ({pose.x:.2f}, {pose.y:.2f})"
            self.get_logger().info(msg)
            self.diag.count("goals_reached")
            self.diag.ok(msg)
        elif waiting:
            self._request("first robot pose")

    def _on_time_jump(self, msg: Odometry) -> None:
        """Time went back (the simulation restarted, a looped bag): the plan belongs to the
        old run. Withdraw it, forget the stop in progress, and plan again for the goal."""
        t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self._lock:
            had_plan = self._active_path is not None
            self._awaiting_stop = False
            self._still_count = 0
            self._pose = None  # the next pose (this message) is a first pose again
            replan = self._goal is not None
        if had_plan:
            self._stop_robot(f"time jumped back to {t:.3f} s on /odom")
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
        with self._lock:
            self._goal = goal
            if goal != self._planned_goal:
                self._planned_target = None  # the last plan's end is not this goal's
        self.get_logger().info(f"goal ({goal.x:.2f}, {goal.y:.2f}, {goal.yaw:.2f})")
        self._request("new goal")

    def _request(self, why: str) -> None:
        """Ask the worker for a plan; a request it has not started yet is replaced (and the
        plan running is superseded: its generation is no longer the newest)."""
        with self._lock:
            self._generation += 1
        self._worker.submit(why)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        values = dict(self._values)
        for p in params:
            if p.name not in values:
                continue
            values[p.name] = p.value
        try:
            config = config_from(values)
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self._values = values
            self.config = config
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ worker
    def _warm_up(self) -> None:
        from .wave import warm_up

        took = warm_up()  # the compiled NF1 wave: paid here, not on the first goal
        if took > 0.5:
            self.get_logger().info(f"NF1 wave compiled in {took:.1f} s (cached for later starts)")

    def _work(self, why: str) -> None:
        with self._lock:
            gen = self._generation
            omap, key, start, goal = self._map, self._map_key, self._pose, self._goal
            active = self._active_path
            config = self.config
            values = dict(self._values)
            self._plans += 1
            plan_index = self._plans
        self._plan_once(gen, omap, key, start, goal, config, values, plan_index, why, active)

    def _internal_error(self, exc: Exception) -> None:
        """A bug must not kill the worker: said, and the next request is served."""
        self.get_logger().error(f"planner worker: {exc!r}")
        self.diag.error(f"internal error: {exc!r}")

    def _plan_once(self, gen, omap, key, start, goal, config, values, plan_index, why="", active=None) -> None:
        if goal is None:
            return
        if omap is None:
            self._reject("cannot plan: no /map received yet", "skipped_plans")
            return
        if start is None:
            self.diag.warn("goal received; waiting for the robot pose on /odom")
            return
        if values["clear_robot_footprint"]:
            omap = with_disc_free(omap, start.x, start.y, config.footprint_radius_m)
            srow, scol = omap.world_to_cell(start.x, start.y)
            key = (key, srow, scol)
        if self._planner is None or self._planner_key != (key, config):
            self._planner = FootstepPlanner(omap, config)  # C-space and NF1 graph of this map
            self._planner_key = (key, config)
        if self._awaiting_stop and why != "robot stopped":
            return  # the walk is being stopped; the plan follows once the robot stands
        cause = why  # what this plan answers, for /diagnostics
        if why == "robot stopped" and self._stop_cause:
            cause = f"{self._stop_cause} (planned from standing)"
        if why == "map changed" and active is not None and values["replan_when_invalid_only"]:
            if remaining_path_free(self._planner.cspace, active, (start.x, start.y)):
                self.diag.count("plans_kept")
                self.diag.ok("map updated; the current plan is still collision-free")
                return
            self.get_logger().info("the updated map blocks the current plan: replanning")
            cause = "map changed: the updated map blocks the current plan"
        if active is not None and values["stop_to_replan"] and why != "robot stopped":
            self._stop_cause = cause
            with self._lock:
                self._awaiting_stop = True
                standing = self._still_count >= 10  # already still (its plan was done): no wait
            self._stop_robot(f"{why}: stopping to plan again from standing")
            if standing:
                with self._lock:
                    self._awaiting_stop = False
                self._request("robot stopped")
            return
        rng = np.random.default_rng([int(values["seed"]), plan_index])

        def superseded() -> bool:
            return self._generation != gen or self._stop

        try:
            plan = self._planner.plan(
                start, goal, rng=rng, time_limit_s=float(values["time_limit_s"]), clock=time.perf_counter,
                should_stop=superseded,
            )
        except PlanningError as exc:
            if superseded():
                return  # a newer request is queued; its result will speak
            self._reject(f"no plan: {exc}", "failed_plans")
            if active is not None:
                self._stop_robot(f"the current plan is blocked and no new one was found ({exc})")
            return
        if superseded():
            return
        with self._lock:
            if self._generation != gen:
                return
            self._active_path = np.asarray(plan.result.path)
        replan = self._planned_goal is not None and self._planned_goal == goal
        self._planned_goal = goal
        self._planned_target = plan.goal or goal
        self._stop_cause = ""
        now = self.get_clock().now().to_msg()
        self.plan_pub.publish(poses_to_path(plan.result.poses(), self.map_frame, now))
        lim = config.footsteps
        self.steps_pub.publish(
            footsteps_to_markers(with_stance_pair(plan.footsteps, (start.x, start.y, start.yaw), lim),
                                 frame_id=self.map_frame, stamp=now,
                                 sole_size=(lim.sole_length_m, lim.sole_width_m, 0.01))
        )
        r = plan.result
        self.diag.count("plans")
        reasons = {"plan_reason": cause, **({"replan_reason": cause} if replan else {})}
        if plan.goal_moved_m > 0:
            reasons["goal_moved_m"] = f"{plan.goal_moved_m:.3f}"
        self.diag.ok(
            f"plan: {len(plan.footsteps)} footsteps, {r.path_length_m:.2f} m in {r.planning_time_s:.3f} s",
            metric=r.metric, tree_size=r.tree_size, planning_time_s=f"{r.planning_time_s:.4f}",
            path_length_m=f"{r.path_length_m:.3f}", footsteps=len(plan.footsteps), plan_index=plan_index,
            **reasons,
        )
        self.get_logger().info(
            f"plan {plan_index}: {len(plan.footsteps)} footsteps, {r.path_length_m:.2f} m, "
            f"{r.tree_size} nodes, {r.planning_time_s * 1e3:.1f} ms"
        )

    def _stop_robot(self, reason: str) -> None:
        """Withdraw the plan: an empty /footsteps (DELETEALL only) stops the walk at the next
        safe point, an empty /plan clears it. The goal stays: the next map update tries again."""
        with self._lock:
            self._active_path = None
        now = self.get_clock().now().to_msg()
        self.steps_pub.publish(footsteps_to_markers([], frame_id=self.map_frame, stamp=now))
        self.plan_pub.publish(poses_to_path([], self.map_frame, now))
        self.diag.count("stops")
        self.get_logger().warn(f"stopping the robot: {reason}")
        self.diag.warn(f"stopped: {reason}")

    def shutdown(self) -> None:
        with self._lock:
            self._stop = True  # a plan in progress stops (superseded)
        self._worker.close()

    def destroy_node(self) -> None:
        self.shutdown()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(PlannerNode, args)


if __name__ == "__main__":
    sys.exit(main())
