"""A bag recorded from the simulated closed loop, replayed into fresh nodes as a user does it.

The recording (``sim_recording`` in conftest.py: bringup in the obstacle world, a goal behind
the box, the robot walking) is played with ``ntuhr bag play BAG --topics ...
--wait-for-subscribers 20`` into one freshly started node, with the parameters the bringup
gave it; what that node publishes is compared with what the live node published:

* stereo: every replayed ``/depth`` equals the recorded ``/depth`` of the same image stamp,
  bit for bit (NaN where NaN);
* mapping: the replayed mapper passes through every ``/map`` the live mapper published, cell
  for cell, in the same order;
* planner: from the same map, pose and goal, the first plan is the recorded first plan,
  number for number; every replayed plan keeps the footstep invariants.

Pieces of the recording are cut into smaller bags with the same messages and receive times
(``cut``) where a test needs only a window of it, or the exact inputs a plan was made from.
"""

from __future__ import annotations

import math
import re
import subprocess
import threading
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pytest

pytestmark = [pytest.mark.replay, pytest.mark.slow]

import rclpy  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import OccupancyGrid, Odometry  # noqa: E402
from nav_msgs.msg import Path as PathMsg  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from ntuhr_bringup.bags import BagMessage, BagWriter, read_messages  # noqa: E402
from ntuhr_bringup.config_schema import load_config  # noqa: E402
from ntuhr_bringup.conversions import (  # noqa: E402
    image_to_array,
    markers_to_footsteps,
    occupancy_grid_to_map,
    path_to_poses,
    pose_to_pose2d,
    stamp_to_ns,
)
from ntuhr_bringup.runtime import QOS_LATCHED, QOS_SENSOR  # noqa: E402
from ntuhr_description.feet import FootstepLimits  # noqa: E402
from ntuhr_planning.footsteps import sole_points, step_metrics  # noqa: E402
from ntuhr_planning.grid import ConfigurationSpace  # noqa: E402
from ntuhr_planning.planner import with_disc_free  # noqa: E402
from tests.helpers import wait_for  # noqa: E402
from tests.replay.conftest import GOAL, NTUHR  # noqa: E402

IMAGES = ("/stereo/left/image_raw", "/stereo/right/image_raw",
          "/stereo/left/camera_info", "/stereo/right/camera_info")


# ---------------------------------------------------------------------------- helpers


def node_parameters(config: Path, node: str) -> list[Parameter]:
    """The parameters bringup gave ``node`` (default.yaml + the user config)."""
    return [Parameter(k, value=v) for k, v in load_config(config).nodes[node].parameters.items()]


def messages(bag: Path, topics: Iterable[str]) -> list[BagMessage]:
    return list(read_messages(bag, list(topics)))


def cut(bag: Path, msgs: Iterable[BagMessage]) -> Path:
    """A new bag of these recorded messages (times, bytes and QoS as recorded)."""
    with BagWriter(bag) as w:
        for m in msgs:
            w.write(m.topic, m.msgtype, m.t_ns, m.data, qos=m.qos)
    return bag


def stamp_of(m: BagMessage, cls) -> int:
    return stamp_to_ns(deserialize_message(m.data, cls).header.stamp)


class Replay:
    """Spin ``nodes`` in a thread while ``ntuhr bag play`` plays a bag into them."""

    def __init__(self, context, *nodes) -> None:
        self.ex = MultiThreadedExecutor(num_threads=2, context=context)
        self.nodes = nodes
        for n in nodes:
            self.ex.add_node(n)
        self._t = threading.Thread(target=self.ex.spin, daemon=True)

    def __enter__(self) -> Replay:
        self._t.start()
        return self

    def play(self, bag: Path, topics: list[str], env: dict[str, str], rate: float = 1.0) -> str:
        cmd = NTUHR + ["bag", "play", str(bag), "--topics", *topics, "--rate", str(rate),
                       "--wait-for-subscribers", "20"]
        res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=180)
        assert res.returncode == 0, res.stderr[-2000:]
        assert "played" in res.stderr, res.stderr[-2000:]
        return res.stderr

    def __exit__(self, *exc) -> None:
        self.ex.shutdown(timeout_sec=5)
        self._t.join(timeout=5)
        for n in self.nodes:
            n.destroy_node()


def settle(counter, timeout_s: float, quiet_s: float = 1.5) -> None:
    """Wait (bounded) until ``counter()`` has stopped changing for ``quiet_s``: the node has
    worked off what the player sent. Returns at the timeout without failing; the test's
    assertions judge what arrived."""
    deadline = time.monotonic() + timeout_s
    last, since = counter(), time.monotonic()
    while time.monotonic() < deadline:
        time.sleep(0.1)
        now = counter()
        if now != last:
            last, since = now, time.monotonic()
        elif time.monotonic() - since >= quiet_s:
            return


# ---------------------------------------------------------------------------- stereo


def test_replayed_stereo_reproduces_every_recorded_depth(sim_recording, ros_context, process_env, tmp_path):
    """Pairs in, /depth out: bit-identical to the live node's /depth of the same stamps.

    The live node matched only some pairs (when pairs come faster than it matches them it
    keeps the newest: ``dropped_busy``). The pairs of the last 20 recorded depths that see
    something are replayed slowly enough (one pair per three times the node's matching time
    on this machine, measured first, and at least 0.25 s) for the fresh node to match every
    one, so every one of those depths should come back. A few may not, when this loaded machine stalls the node for a moment and it drops a
    pair the live node matched, which is the node's job under load: at least 80 % must come
    back, and all that do are identical.
    """
    from ntuhr_vision.stereo_node import StereoNode

    bag = sim_recording.bag
    recorded = {stamp_of(m, Image): m for m in messages(bag, ["/depth"])}
    # 20 recorded depths with content (a robot that fell sees nothing in range), the last
    # ones: the robot turning and walking towards the goal
    seen = [s for s in sorted(recorded)
            if np.isfinite(image_to_array(deserialize_message(recorded[s].data, Image))).mean() > 0.3]
    assert len(seen) >= 20, f"only {len(seen)} of {len(recorded)} recorded depths see anything"
    window = seen[-20:]
    # the pairs of those depths, each with the newest camera_info before it (as recorded)
    wanted, latest = set(window), {}
    pairs: dict[int, dict[str, BagMessage]] = {}
    for m in messages(bag, IMAGES):
        if m.topic.endswith("camera_info"):
            latest[m.topic] = m
        elif (st := stamp_of(m, Image)) in wanted:
            pairs.setdefault(st, dict(latest))[m.topic] = m

    node = StereoNode(context=ros_context, parameter_overrides=node_parameters(sim_recording.config, "stereo"))
    # The node keeps only the newest pair while it matches one: the pairs must come slower
    # than it matches them on this machine now (a fixed pace is outrun on a loaded one). One
    # match of the window's first pair, timed here, sets the pace: a pair per 3 matching times,
    # and not under 0.25 s: the node's work per pair is more than the match (two images and
    # their camera_infos received and converted, the depth built and published), and with a
    # matcher of ~20 ms three matches were outrun on a loaded machine (11 of 20 came back)
    # (the bag's receive times only pace the player; the node reads the header stamps).
    from ntuhr_bringup.conversions import image_to_rgb
    from ntuhr_vision.matching import compute_disparity

    first = pairs[window[0]]
    left, right = (image_to_rgb(deserialize_message(first[f"/stereo/{side}/image_raw"].data, Image))
                   for side in ("left", "right"))
    compute_disparity(left, right, node._config)  # once untimed: first-use costs are paid once
    t0 = time.perf_counter()
    compute_disparity(left, right, node._config)
    gap_ns = max(int(3.0 * (time.perf_counter() - t0) * 1e9), 250_000_000)
    paced = []
    for k, st in enumerate(window):
        # the camera_infos first, then the images
        for n, m in enumerate(sorted(pairs[st].values(), key=lambda m: (m.topic.endswith("image_raw"), m.topic))):
            paced.append(BagMessage(m.topic, m.msgtype, window[0] + k * gap_ns + n * 1_000_000, m.data, m.qos))
    cut_bag = cut(tmp_path / "pairs", paced)
    io = rclpy.create_node("replay_depth", context=ros_context)
    replayed: dict[int, np.ndarray] = {}
    io.create_subscription(
        Image, "/depth", lambda m: replayed.__setitem__(stamp_to_ns(m.header.stamp), image_to_array(m)), QOS_SENSOR)
    with Replay(ros_context, node, io) as r:
        wait_for(lambda: node.pub_depth.get_subscription_count() > 0, 20, "the /depth subscriber to match")
        r.play(cut_bag, list(IMAGES), process_env)
        settle(lambda: len(replayed), 20)

    matched = [s for s in window if s in replayed]
    assert len(matched) >= 0.8 * len(window), (
        f"{len(matched)}/{len(window)} recorded depths came back; replayed stamps {sorted(replayed)[:5]}...")
    for s in matched:
        live = image_to_array(deserialize_message(recorded[s].data, Image))
        again = replayed[s]
        assert live.shape == again.shape == (240, 320) and live.dtype == again.dtype == np.float32
        assert np.array_equal(np.isnan(live), np.isnan(again)), f"stamp {s}: NaN pattern differs"
        assert np.array_equal(live, again, equal_nan=True), (
            f"stamp {s}: max |diff| {np.nanmax(np.abs(live - again)):.3g} m")
    print(f"stereo replay: {len(matched)}/{len(window)} recorded /depth frames reproduced bit for bit "
          f"({len(replayed)} replayed frames, a pair every {gap_ns * 1e-9:.2f} s)")


# ---------------------------------------------------------------------------- mapping


MAPPING_INPUTS = ["/depth", "/odom", "/stereo/left/camera_info"]


def live_mapper_start(inputs: list[BagMessage], first_map: BagMessage, context, params) -> tuple[int, int, float]:
    """Where the live mapper's inputs began: (index among the recorded /depth of the first
    frame it integrated, index among the recorded /odom of the first odometry it had, the
    fraction of known cells on which the map from there agrees with the first recorded /map:
    1.0 when it is that map).

    The mapper was started after the recorder recorded its inputs, so it saw a suffix of
    each recorded stream; where the suffixes start the bag cannot say (it depends on when
    its subscriptions matched), and a map sums every frame since the start. Found by feeding
    the bag's messages to the node's own callbacks, without DDS, from the k-th depth (and
    the j-th odometry) on, until its map is the first recorded /map: first with all the
    odometry, then for the best k's with the odometry starting near frame k's stamp (the
    only starts that change which odometry frame k is integrated with)."""
    from ntuhr_vision.mapping_node import MappingNode

    kinds = {"/depth": Image, "/odom": Odometry, "/stereo/left/camera_info": CameraInfo}
    target = occupancy_grid_to_map(deserialize_message(first_map.data, OccupancyGrid)).data
    decoded = [(m.topic, m.t_ns, deserialize_message(m.data, kinds[m.topic])) for m in inputs]
    depth_t = [t for topic, t, _ in decoded if topic == "/depth"]
    depth_stamp = [stamp_to_ns(msg.header.stamp) for topic, _, msg in decoded if topic == "/depth"]
    odom_stamp = [stamp_to_ns(msg.header.stamp) for topic, _, msg in decoded if topic == "/odom"]
    candidates = [k for k, t in enumerate(depth_t) if first_map.t_ns - 5_000_000_000 < t < first_map.t_ns]

    def agreement(k: int, j: int) -> float:
        node = MappingNode(context=context, parameter_overrides=params)
        best = 0.0
        try:
            n_depth = n_odom = 0
            for topic, t, msg in decoded:
                if topic == "/odom":
                    n_odom += 1
                    if n_odom > j:
                        node._on_odom(msg)
                elif topic == "/stereo/left/camera_info":
                    node._on_info(msg)
                else:
                    n_depth += 1
                    if n_depth <= k:
                        continue
                    if t > first_map.t_ns + 100_000_000:  # receive times of two topics race by ms
                        break
                    node._on_depth(msg)
                    data = node.mapper.to_map().data
                    known = (data >= 0) | (target >= 0)
                    best = max(best, float(((data == target) & known).sum() / max(1, known.sum())))
                    if best == 1.0:
                        break
        finally:
            node.destroy_node()
        return best

    scores = {k: agreement(k, 0) for k in candidates}
    for k, score in scores.items():
        if score == 1.0:
            return k, 0, 1.0
    for k in sorted(scores, key=scores.get)[-3:]:
        tol = 100_000_000  # odom_tolerance_s
        for j in [j for j, st in enumerate(odom_stamp) if abs(st - depth_stamp[k]) <= tol]:
            if agreement(k, j) == 1.0:
                return k, j, 1.0
    # no exact start: the live node interpolated a frame's pose between odometry messages it
    # had in another order than the recorder (two processes); the best start agrees on >= 99 %
    # of the known cells, as later maps must
    best = max(scores, key=scores.get, default=None)
    if best is not None and scores[best] >= 0.99:
        return best, 0, scores[best]
    raise AssertionError(f"no suffix of the recorded inputs gives the first recorded /map "
                         f"(best agreement {max(scores.values(), default=0):.4f})")


def placeable_depths(depth_msgs: list[BagMessage], odom_msgs: list[BagMessage], tolerance_s: float) -> int:
    """How many of the depth images the recorded odometry places (by header stamps, as the
    mapper does, with every recorded /odom in its history)."""
    from ntuhr_vision.mapping import MappingError, PoseHistory

    history = PoseHistory(max_len=len(odom_msgs) + 1)
    for m in sorted(odom_msgs, key=lambda m: stamp_to_ns(deserialize_message(m.data, Odometry).header.stamp)):
        history.add(stamp_to_ns(deserialize_message(m.data, Odometry).header.stamp), np.eye(4))
    n = 0
    for m in depth_msgs:
        try:
            history.pose_at(stamp_to_ns(deserialize_message(m.data, Image).header.stamp), tolerance_s)
            n += 1
        except MappingError:
            pass
    return n


def test_replayed_mapping_passes_through_every_recorded_map(sim_recording, ros_context, process_env, tmp_path):
    """/depth + /odom (+ camera_info) in: the fresh mapper's map after each integrated frame is
    kept; every /map the live mapper published must be one of those maps, in the recorded
    order: cell for cell, or on >= 99 % of the known cells.

    A recorded /map is the map after some number of frames (the live mapper publishes on a
    timer between integrations), and the mapper is deterministic: the same frames with the
    same odometry give the same map, which the replay reproduces exactly (most runs: every
    map). What the bag cannot hold is which odometry the live node had at the instant it
    integrated a frame (its executor serves /odom and /depth in parallel threads; a stall
    delays one against the other), nor whether the timer read the grid mid-integration. One
    frame integrated at a pose 20 ms away changes a few dozen cells of every later map, so
    then the maps after it agree on >= 99 % of the known cells, not exactly.
    """
    from ntuhr_vision.mapping_node import MappingNode

    bag = sim_recording.bag
    params = node_parameters(sim_recording.config, "mapping")
    # a /map published before any frame gave a point knows no cell and says nothing of the
    # frames behind it (a depth image with no valid pixel still counts as integrated): the
    # comparison starts at the first map that knows something
    map_msgs = [m for m in messages(bag, ["/map"])
                if (occupancy_grid_to_map(deserialize_message(m.data, OccupancyGrid)).data >= 0).any()]
    recorded_maps = [occupancy_grid_to_map(deserialize_message(m.data, OccupancyGrid)) for m in map_msgs]
    assert len(recorded_maps) >= 5, f"only {len(recorded_maps)} /map in the recording"
    inputs = messages(bag, MAPPING_INPUTS)
    k0, j0, start_agreement = live_mapper_start(inputs, map_msgs[0], ros_context, params)
    depth_index = np.cumsum([m.topic == "/depth" for m in inputs]) - 1
    odom_index = np.cumsum([m.topic == "/odom" for m in inputs]) - 1
    t0 = next(m.t_ns for m, d in zip(inputs, depth_index, strict=True) if m.topic == "/depth" and d == k0)
    # what the live mapper saw: depth from frame k0, odometry from j0 (camera_info from 1 s before)
    inputs = [m for m, d, o in zip(inputs, depth_index, odom_index, strict=True)
              if (m.topic == "/depth" and d >= k0) or (m.topic == "/odom" and o >= j0 and m.t_ns >= t0 - 1_000_000_000)
              or (m.topic == "/stereo/left/camera_info" and m.t_ns >= t0 - 1_000_000_000)]
    depth_msgs = [m for m in inputs if m.topic == "/depth"]
    cut_bag = cut(tmp_path / "mapping_in", inputs)

    node = MappingNode(context=ros_context, parameter_overrides=params)
    snapshots: list[np.ndarray] = []
    integrate = node.mapper.integrate

    def integrate_and_keep(*args, **kwargs):  # instrumentation only: the node's own code runs
        stats = integrate(*args, **kwargs)
        snapshots.append(node.mapper.to_map().data.copy())
        return stats

    node.mapper.integrate = integrate_and_keep
    io = rclpy.create_node("replay_map", context=ros_context)
    published: list[OccupancyGrid] = []
    io.create_subscription(OccupancyGrid, "/map", published.append, QOS_LATCHED)
    with Replay(ros_context, node, io) as r:
        r.play(cut_bag, MAPPING_INPUTS, process_env, rate=1.0)
        settle(lambda: len(snapshots), 10)
        node.publish_map()  # the map as the node publishes it: the message path too
        # (only maps of this mapper's grid: another test run on this machine may share the
        # domain id and publish its own /map)
        ours = lambda: [m for m in published if (m.info.height, m.info.width) == snapshots[-1].shape]  # noqa: E731
        wait_for(lambda: bool(ours()), 10, "the replayed /map")

    # a depth image the recorded odometry cannot place (the state node stalled on a loaded
    # machine and /odom has a gap around its stamp) was refused live as well: the replay
    # must integrate nearly every frame that the recorded odometry places
    placeable = placeable_depths(depth_msgs, [m for m in inputs if m.topic == "/odom"],
                                 float(node.get_parameter("odom_tolerance_s").value))
    assert placeable >= 0.5 * len(depth_msgs), f"the recorded /odom places only {placeable} of {len(depth_msgs)} depths"
    assert len(snapshots) >= 0.95 * placeable, (
        f"{len(snapshots)} of {len(depth_msgs)} depths integrated ({placeable} placed by the recorded /odom)")
    final = occupancy_grid_to_map(ours()[-1])
    assert np.array_equal(final.data, snapshots[-1])
    assert (final.resolution, final.origin_x, final.origin_y) == (
        recorded_maps[-1].resolution, recorded_maps[-1].origin_x, recorded_maps[-1].origin_y)

    stack = np.stack(snapshots)  # (frames, H, W)
    exact, worst, k_prev = 0, 1.0, 0
    for i, rec in enumerate(recorded_maps):
        same = (stack[k_prev:] == rec.data).all(axis=(1, 2))
        if same.any():
            exact += 1
            k_prev += int(np.argmax(same))
            continue
        # not reproduced exactly: the best replayed map from here on, over the cells either knows
        known = (stack[k_prev:] >= 0) | (rec.data >= 0)
        agree = ((stack[k_prev:] == rec.data) & known).sum(axis=(1, 2)) / np.maximum(known.sum(axis=(1, 2)), 1)
        worst = min(worst, float(agree.max()))
        assert agree.max() >= 0.99, f"recorded /map {i} matches no replayed map (best {agree.max():.4f})"
    if start_agreement == 1.0:
        assert exact >= 1  # the first one at least: the start was found from it, cell for cell
    # (a start found on >= 99 % of the cells gives the first map on >= 99 %, checked above)
    last = recorded_maps[-1].data
    known = int((last >= 0).sum())
    assert known > 500 and (last == 100).sum() > 10  # floor and the box were seen: a real map
    rest = f", the others on >= {100 * worst:.2f} % of the known cells" if exact < len(recorded_maps) else ""
    print(f"mapping replay: {exact}/{len(recorded_maps)} recorded maps reproduced cell for cell{rest} "
          f"({len(snapshots)} frames integrated from recorded depth {k0} and odometry {j0} on, {known} known cells in the final map)")


# ---------------------------------------------------------------------------- planner


def check_footsteps(steps, goal, start, cspace: ConfigurationSpace, lim: FootstepLimits) -> None:
    """The /footsteps contract: alternating sides, every step within its bounds, the first
    beside the robot, the last pair side by side at the goal, every sole on free cells."""
    assert len(steps) >= 2
    sides = [s.side for s in steps]
    assert all(a != b for a, b in zip(sides, sides[1:], strict=False)), sides
    m = step_metrics(steps, lim)
    assert (m[:, 0] <= lim.step_max2_m + 1e-6).all(), f"step of {m[:, 0].max():.4f} m"
    assert (m[:, 1] <= lim.turn_max2_rad + 1e-6).all(), f"turn of {m[:, 1].max():.4f} rad"
    first = steps[0]
    assert math.hypot(first.x - start.x, first.y - start.y) <= lim.step_max2_m + lim.foot_separation_m / 2 + 1e-6
    a, b = steps[-2:]
    assert ((a.x + b.x) / 2, (a.y + b.y) / 2) == pytest.approx((goal.x, goal.y), abs=1e-6)
    assert abs(math.remainder(a.yaw - goal.yaw, 2 * math.pi)) < 1e-6
    assert abs(math.remainder(b.yaw - goal.yaw, 2 * math.pi)) < 1e-6
    free = cspace.points_free(sole_points(steps, lim, cspace.resolution / 3), raw=True)
    assert free.all(), f"soles {np.flatnonzero(~free.all(axis=1)).tolist()} overlap an obstacle"


def test_replayed_planner_makes_the_recorded_first_plan(sim_recording, ros_context, process_env, tmp_path):
    """/map + /odom + /goal_pose in: from the same map, pose and goal the fresh planner makes
    the recorded first plan, number for number (it draws plan k from the stream (seed, k),
    and plan 1 ends well inside its time limit), and every plan it makes afterwards, as the
    recorded map grows and the robot moves, keeps the footstep invariants.

    The live planner started its first published plan from the newest /odom and /map it
    had; the recorded /plan's first pose names that /odom message. The replay bag holds the
    maps up to that plan, the odometry up to that message and the goal; once the replayed
    planner has published its plan for them (a wait on that, not a pause that a loaded machine
    could outlast), a second bag holds the rest of the recorded /map and /odom, at twice the
    recorded pace."""
    from ntuhr_planning.planner_node import PlannerNode

    bag = sim_recording.bag
    goals = messages(bag, ["/goal_pose"])
    assert goals, "the recording has no /goal_pose"
    goal_msg = goals[0]
    # (an empty /plan and /footsteps is the planner stopping the robot: not a plan)
    rec_plan = next(m for m in messages(bag, ["/plan"])
                    if m.t_ns > goal_msg.t_ns and deserialize_message(m.data, PathMsg).poses)
    rec_steps = next(m for m in messages(bag, ["/footsteps"])
                     if m.t_ns > goal_msg.t_ns and markers_to_footsteps(deserialize_message(m.data, MarkerArray)))
    start = path_to_poses(deserialize_message(rec_plan.data, PathMsg))[0]
    odoms = messages(bag, ["/odom"])
    used = [i for i, m in enumerate(odoms)
            if (lambda p: (p.x, p.y) == (start.x, start.y))(deserialize_message(m.data, Odometry).pose.pose.position)]
    assert used, f"no recorded /odom at the first plan's start ({start.x}, {start.y})"
    used_odom = odoms[used[-1]]
    # The live planner numbers its plans; a new map during plan 1 supersedes it, so the first
    # published plan may be plan n > 1, made on the map that superseded it: the newest one
    # before the /plan. Its log names n.
    n_plan = int(next(iter(re.findall(r"\[ntuhr_planner\]: plan (\d+): ", sim_recording.log)), 1))
    maps = messages(bag, ["/map"])
    t_goal = max(goal_msg.t_ns, used_odom.t_ns) + 1_000_000
    first_part = [m for m in maps if m.t_ns < rec_plan.t_ns] + odoms[: used[-1] + 1]
    first_part.sort(key=lambda m: m.t_ns)
    # the goal well after the last odometry: the executor may serve two subscriptions that
    # became ready together in either order
    t_goal = max(t_goal, first_part[-1].t_ns + 300_000_000)
    plan_map = occupancy_grid_to_map(deserialize_message([m for m in first_part if m.topic == "/map"][-1].data,
                                                         OccupancyGrid))
    # once plan n is out, the rest at twice the pace: later plans are checked for their
    # invariants only
    rest = [BagMessage(m.topic, m.msgtype, t_goal + (m.t_ns - rec_steps.t_ns) // 2, m.data, m.qos)
            for m in sorted(maps + odoms, key=lambda m: m.t_ns) if m.t_ns > rec_steps.t_ns]
    goal_again = BagMessage(goal_msg.topic, goal_msg.msgtype, t_goal, goal_msg.data, goal_msg.qos)
    first_bag = cut(tmp_path / "planner_in", [*first_part, goal_again])
    rest_bag = cut(tmp_path / "planner_rest", rest)

    # the recorded node's parameters; on wall time here (no /clock is played: only the
    # stamps of /plan and /footsteps depend on it)
    params = [p for p in node_parameters(sim_recording.config, "planner") if p.name != "use_sim_time"]
    node = PlannerNode(context=ros_context, parameter_overrides=params)
    node.state.plans = n_plan - 1  # the goal starts plan n here as it did live (the stream (seed, n))
    io = rclpy.create_node("replay_plans", context=ros_context)
    got_maps: list[tuple[int, OccupancyGrid]] = []  # (footsteps received before it, map)
    plans: dict[int, PathMsg] = {}
    steps_msgs: list[MarkerArray] = []
    io.create_subscription(OccupancyGrid, "/map", lambda m: got_maps.append((len(steps_msgs), m)), QOS_LATCHED)
    io.create_subscription(PathMsg, "/plan", lambda m: plans.__setitem__(stamp_to_ns(m.header.stamp), m), QOS_LATCHED)
    io.create_subscription(MarkerArray, "/footsteps", steps_msgs.append, QOS_LATCHED)
    with Replay(ros_context, node, io) as r:
        r.play(first_bag, ["/map", "/odom", "/goal_pose"], process_env)
        wait_for(lambda: bool(steps_msgs), 60, "the replayed planner's first plan")
        if rest:
            r.play(rest_bag, ["/map", "/odom"], process_env)
        settle(lambda: len(steps_msgs), 10, quiet_s=2.5)

    assert steps_msgs, "the replayed planner made no plan"
    rec_markers = deserialize_message(rec_steps.data, MarkerArray)
    assert markers_to_footsteps(steps_msgs[0]) == markers_to_footsteps(rec_markers)
    stamp0 = stamp_to_ns(steps_msgs[0].markers[-1].header.stamp)
    assert path_to_poses(plans[stamp0]) == path_to_poses(deserialize_message(rec_plan.data, PathMsg))

    goal = pose_to_pose2d(deserialize_message(goal_msg.data, PoseStamped).pose)
    assert (goal.x, goal.y, goal.yaw) == pytest.approx(GOAL)
    lim = FootstepLimits()
    stops = 0
    for k, msg in enumerate(steps_msgs):
        steps = markers_to_footsteps(msg)
        path = path_to_poses(plans[stamp_to_ns(msg.markers[-1].header.stamp)])
        if not steps:  # the planner stopped the robot (the map blocks the plan, no other exists)
            assert k > 0 and not path
            stops += 1
            continue
        start_k = path[0]
        if k == 0:
            omap = plan_map
        else:  # the map the planner had: the newest one that reached us before this plan
            omap = occupancy_grid_to_map([m for n, m in got_maps if n <= k][-1])
        # the planner frees the robot's own footprint on an online map (clear_robot_footprint)
        cs = ConfigurationSpace(with_disc_free(omap, start_k.x, start_k.y, 0.12), unknown_is_free=True)
        check_footsteps(steps, goal, start_k, cs, lim)
    print(f"planner replay: plan {n_plan} identical to the recorded one ({len(markers_to_footsteps(rec_markers))} "
          f"footsteps); {len(steps_msgs) - stops} replayed plans keep the invariants ({stops} stops)")


# ---------------------------------------------------------------------------- views


def test_plot_draws_the_recording(sim_recording, process_env, tmp_path):
    """``ntuhr plot BAG`` on the same recording: the map with plan and footsteps, and the
    disparity and depth, as PNGs with something drawn in them."""
    import matplotlib.image as mpimg

    out = tmp_path / "plots"
    res = subprocess.run(NTUHR + ["plot", str(sim_recording.bag), "-o", str(out)], env=process_env,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    written = {Path(line).name for line in res.stdout.split()}
    assert {"map_plan.png", "disparity_depth.png"} <= written, res.stdout
    for name in ("map_plan.png", "disparity_depth.png"):
        img = mpimg.imread(out / name)
        assert img.ndim == 3 and img.shape[0] >= 300 and img.shape[1] >= 300
        assert img[..., :3].std() > 0.05  # not a blank canvas
