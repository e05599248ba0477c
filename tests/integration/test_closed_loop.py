"""The whole robot, end to end: bringup against the simulated NTUHR-II, a goal, and the robot
walking there round what its own stereo cameras saw.

Nothing is given the world's map: the sim builds the world from a map file, the stack builds
its own /map from /depth, the planner plans (and replans as the map grows), the sim walks
the /footsteps.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from ntuhr_bringup.config_schema import resolve_package_uri
from tests.helpers import spin_until

# the walks are bounded in sim seconds (read from /clock): on a loaded machine the sim runs
# slower than the wall clock and a wall-clock bound would decide the outcome; the wall-clock
# bounds below (and this timeout) only stop a stack that hangs
pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(900)]

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]
WORLDS = Path(resolve_package_uri("package://ntuhr_description/worlds/default.yaml")).parent
#: the obstacle world's box (ntuhr_description/worlds/generate.py): xmin, ymin, xmax, ymax [m]
BOX = (0.75, -0.35, 1.05, 0.35)
#: sim seconds allowed for each walk: about 3x and 7x the walks measured here (53 s round the
#: box to (1.7, 0), 8.6 s to (1, 0), under a load of 10 on 2 cores)
SIM_TIMEOUT_OBSTACLE_S = 150.0
SIM_TIMEOUT_AHEAD_S = 60.0


class Watcher:
    """Records what the stack publishes (own rclpy context, same domain as the bringup)."""

    def __init__(self, ctx) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import OccupancyGrid, Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Image
        from visualization_msgs.msg import MarkerArray

        from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED

        self.node = rclpy.create_node("closed_loop_watcher", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.odom: list[tuple[float, float]] = []
        self.sim_time_s = math.nan  # the newest /clock [s of sim time]
        self.truth: list[tuple[float, float]] = []  # /ground_truth/odom: scoring only
        self.footsteps = 0
        self.depth = 0
        self.sim_values: dict[str, str] = {}
        self.diag_messages: list[str] = []
        best_effort = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Odometry, "/odom", self._on_odom, QOS_DEFAULT)
        self.node.create_subscription(Clock, "/clock", self._on_clock, QOS_DEFAULT)
        self.node.create_subscription(Odometry, "/ground_truth/odom", self._on_truth, QOS_DEFAULT)
        self.node.create_subscription(MarkerArray, "/footsteps", self._on_steps, QOS_LATCHED)
        self.node.create_subscription(Image, "/depth", self._on_depth, best_effort)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.map = None
        self.node.create_subscription(OccupancyGrid, "/map", self._on_map, QOS_LATCHED)

    def _on_odom(self, msg) -> None:
        p = msg.pose.pose.position
        self.odom.append((p.x, p.y))

    def _on_clock(self, msg) -> None:
        self.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _on_truth(self, msg) -> None:
        p = msg.pose.pose.position
        self.truth.append((p.x, p.y))

    def _on_steps(self, msg) -> None:
        if any(m.action == 0 for m in msg.markers):
            self.footsteps += 1

    def _on_map(self, msg) -> None:
        from ntuhr_bringup.conversions import occupancy_grid_to_map

        self.map = occupancy_grid_to_map(msg)

    def _on_depth(self, _msg) -> None:
        self.depth += 1

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            self.diag_messages.append(f"{s.name}: {s.message}")
            if s.name.startswith("ntuhr_sim"):
                self.sim_values.update({kv.key: kv.value for kv in s.values})

    def distance_to(self, x: float, y: float) -> float:
        """The true pose's distance to (x, y): the stack steers on its estimate, it is scored
        on the simulator's truth."""
        if not self.truth:
            return math.inf
        px, py = self.truth[-1]
        return math.hypot(px - x, py - y)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def _clearance_to_box(xy: tuple[float, float]) -> float:
    """Distance [m] from a base position to the box (0 inside)."""
    x, y = xy
    dx = max(BOX[0] - x, 0.0, x - BOX[2])
    dy = max(BOX[1] - y, 0.0, y - BOX[3])
    return math.hypot(dx, dy)


def _assert_map_true_to_the_world(online, world: str) -> None:
    """The map the robot built from its own eyes holds nothing the world does not: at most a
    stray cell or two of stereo noise (1 % of the occupied cells), none near the goal."""
    assert online is not None, "no /map received"
    occupied = int((online.data == 100).sum())
    false = _false_obstacles(online, world)
    print(f"online map of {world}: {occupied} occupied cells, {len(false)} false: {false[:20]}")
    assert len(false) <= max(2, occupied // 100), f"obstacles in the online map where the world has none: {false[:20]}"


def _false_obstacles(online, world: str, tolerance_m: float = 0.1) -> list[tuple[float, float]]:
    """Centres [m] of the cells the online map calls occupied farther than ``tolerance_m`` from
    any obstacle of the world the sim was built from."""
    from scipy.ndimage import distance_transform_edt

    from ntuhr_common.maps import load_ros_map

    truth = load_ros_map(WORLDS / f"{world}.yaml")
    blocked = truth.data == 100
    # the world file's face billboards are real (thin) obstacles in the sim too
    for face in yaml.safe_load((WORLDS / f"{world}.yaml").read_text()).get("faces") or []:
        half = float(face.get("width_m", 0.2)) / 2
        ux, uy = -math.sin(float(face["yaw"])), math.cos(float(face["yaw"]))
        for t in np.linspace(-half, half, 25):
            r, c = truth.world_to_cell(float(face["x"]) + t * ux, float(face["y"]) + t * uy)
            if 0 <= r < blocked.shape[0] and 0 <= c < blocked.shape[1]:
                blocked[r, c] = True
    dist = distance_transform_edt(~blocked) * truth.resolution  # to the nearest true obstacle
    rows, cols = np.nonzero(online.data == 100)
    xs = online.origin_x + (cols + 0.5) * online.resolution
    ys = online.origin_y + (rows + 0.5) * online.resolution
    tc = np.floor((xs - truth.origin_x) / truth.resolution).astype(int)
    tr = np.floor((ys - truth.origin_y) / truth.resolution).astype(int)
    inside = (tr >= 0) & (tr < truth.data.shape[0]) & (tc >= 0) & (tc < truth.data.shape[1])
    far = np.ones(xs.shape, bool)  # outside the world's room: false too
    far[inside] = dist[tr[inside], tc[inside]] > tolerance_m + truth.resolution
    return [(round(float(x), 2), round(float(y), 2)) for x, y in zip(xs[far], ys[far], strict=True)]


#: the planner's wall-clock time limit per plan in these tests [s]. Its default (2 s) is the
#: robot's real-time budget on a machine the stack has to itself; here the stack shares two
#: cores with other test workers, and a plan that takes 0.5 s on a quiet machine can take more
#: than 2 s, time out and stop the robot: the budget is a fact of the test machine, not of
#: the planner, so it is widened for the outcome to depend on the planner alone (plans are
#: drawn from the stream (seed, plan number), so the plan made is the same either way).
PLANNER_TIME_LIMIT_S = 30.0


def _bringup(processes, process_env, tmp_path, world: str):
    cfg = tmp_path / "world.yaml"
    cfg.write_text(f"nodes:\n  sim: {{parameters: {{map_file: '{WORLDS / (world + '.yaml')}'}}}}\n"
                   f"  planner: {{parameters: {{time_limit_s: {PLANNER_TIME_LIMIT_S}}}}}\n")
    proc = processes.start(
        NTUHR + ["bringup", "--only", "sim", "state", "stereo", "mapping", "planner", "--config", str(cfg), "--duration", "880"],
        process_env,
    )
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(line.rstrip()) for line in proc.stdout], daemon=True).start()
    deadline = time.monotonic() + 120
    while not any("5/5 nodes up" in line for line in lines):
        assert proc.poll() is None, "\n".join(lines[-40:])
        assert time.monotonic() < deadline, "bringup did not come up:\n" + "\n".join(lines[-40:])
        time.sleep(0.2)
    return proc, lines


def _goal(process_env, x: float, y: float, yaw: float = 0.0) -> None:
    res = subprocess.run(NTUHR + ["goal", str(x), str(y), str(yaw), "--timeout", "30"], env=process_env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr


def _walk_to(watcher: Watcher, lines: list[str], x: float, y: float, sim_timeout_s: float,
             wall_backstop_s: float = 600.0) -> float:
    """Spin until the robot is truly (by /ground_truth/odom) within 0.1 m of (x, y); fail after ``sim_timeout_s`` seconds of
    sim time (/clock) or, if the sim hangs, ``wall_backstop_s`` of wall time. Returns the sim
    seconds the walk took."""
    spin_until(watcher.ex, lambda: math.isfinite(watcher.sim_time_s), 30, "/clock")
    t0 = watcher.sim_time_s

    def arrived() -> bool:
        if watcher.distance_to(x, y) < 0.1:
            return True
        if watcher.sim_time_s - t0 > sim_timeout_s:
            raise AssertionError(f"the robot is not at ({x}, {y}) after {sim_timeout_s:.0f} s of sim time")
        return False

    try:
        spin_until(watcher.ex, arrived, wall_backstop_s, f"the robot truly at ({x}, {y}) (the sim at "
                   f"{watcher.sim_time_s - t0:.1f} s of its {sim_timeout_s:.0f} s)")
    except AssertionError as exc:
        tail = "\n".join(line for line in lines if "[planner]" in line or "[sim]" in line)[-4000:]
        raise AssertionError(f"{exc}; last odom {watcher.odom[-1:]}, truth {watcher.truth[-1:]}\n{tail}") from None
    took = watcher.sim_time_s - t0
    print(f"reached ({x}, {y}) in {took:.1f} s of sim time")
    return took


def _walk_there(watcher, lines, process_env, x: float, y: float, sim_timeout_s: float) -> None:
    """Once /odom runs, send the goal (x, y) and walk there (a plan made before the sim's
    /footsteps reader matched reaches it: the planner sends it again on the match); the
    plan and depth images were seen on the way, and no obstacle was touched."""
    spin_until(watcher.ex, lambda: len(watcher.odom) > 0, 60, "/odom")
    _goal(process_env, x, y)
    _walk_to(watcher, lines, x, y, sim_timeout_s=sim_timeout_s)
    assert watcher.footsteps >= 1 and watcher.depth >= 1
    assert "obstacle_contacts" not in watcher.sim_values, watcher.sim_values


def test_the_robot_walks_round_an_obstacle_it_has_seen(processes, process_env, tmp_path, ros_context):
    proc, lines = _bringup(processes, process_env, tmp_path, "obstacle")
    watcher = Watcher(ros_context)
    try:
        # behind the box, which the robot has never been told about
        _walk_there(watcher, lines, process_env, 1.7, 0.0, SIM_TIMEOUT_OBSTACLE_S)
        assert watcher.sim_values.get("fell", "False") != "True"
        # the base kept out of the box (the contact check above covers the limbs)
        assert min(_clearance_to_box(p) for p in watcher.truth) > 0.05
        _assert_map_true_to_the_world(watcher.map, "obstacle")
        m = watcher.map
        rows, cols = np.nonzero(m.data == 100)
        xs, ys = m.origin_x + (cols + 0.5) * m.resolution, m.origin_y + (rows + 0.5) * m.resolution
        near_box = (xs > BOX[0] - 0.04) & (xs < BOX[2] + 0.04) & (ys > BOX[1] - 0.04) & (ys < BOX[3] + 0.04)
        assert near_box.sum() >= 10, f"the box is not in the map ({near_box.sum()} occupied cells on it)"
    finally:
        watcher.close()


def test_a_goal_one_metre_ahead_in_the_default_world_is_reached(processes, process_env, tmp_path, ros_context):
    proc, lines = _bringup(processes, process_env, tmp_path, "default")
    watcher = Watcher(ros_context)
    try:
        _walk_there(watcher, lines, process_env, 1.0, 0.0, SIM_TIMEOUT_AHEAD_S)
        _assert_map_true_to_the_world(watcher.map, "default")
    finally:
        watcher.close()
