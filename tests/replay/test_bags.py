"""``ntuhr bag record | play | info`` as users run them: separate processes, real DDS."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import spin_until, wait_for

pytestmark = [pytest.mark.replay]

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]


def _node(ctx, name):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    node = rclpy.create_node(name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    return node, ex


@pytest.mark.slow
def test_recording_2000_images_at_100hz_loses_nothing(ros_context, processes, process_env, tmp_path):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    from ntuhr_bringup.bags import bag_info, read_messages
    from ntuhr_bringup.conversions import array_to_image, image_to_array, ns_to_stamp

    bag = tmp_path / "images"
    rec = processes.start(NTUHR + ["bag", "record", "-o", str(bag), "/stereo/left/image_raw"], process_env)
    node, ex = _node(ros_context, "image_source")
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Image, "/stereo/left/image_raw", qos)
    wait_for(lambda: pub.get_subscription_count() > 0, 20, "the recorder to subscribe")
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (240, 320, 3), dtype=np.uint8) for _ in range(4)]
    n = 2000
    t0 = time.monotonic()
    for i in range(n):
        pub.publish(array_to_image(frames[i % 4], "rgb8", stamp=ns_to_stamp(i), frame_id="left_camera_optical_frame"))
        due = t0 + (i + 1) / 100.0
        time.sleep(max(0.0, due - time.monotonic()))
    import rclpy

    assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=20))
    time.sleep(0.5)  # acked by the reader's DDS layer; give the recorder's callback time to write
    rec.send_signal(signal.SIGINT)  # and SIGINT mid-run must leave a readable bag
    out, _ = rec.communicate(timeout=20)
    assert rec.returncode == 0, out
    info = bag_info(bag)
    assert info["version"] == 9 and info["storage"] == "mcap"
    assert info["topics"]["/stereo/left/image_raw"]["count"] == n, out
    from rclpy.serialization import deserialize_message

    for k, m in enumerate(read_messages(bag)):
        if k % 499 == 0:
            img = deserialize_message(m.data, Image)
            i = img.header.stamp.nanosec
            np.testing.assert_array_equal(image_to_array(img), frames[i % 4])
    node.destroy_node()


def test_latched_map_is_recorded_as_transient_local_in_sqlite3(ros_context, processes, process_env, tmp_path):
    from nav_msgs.msg import OccupancyGrid

    from ntuhr_bringup.bags import bag_info, bag_topics, read_messages
    from ntuhr_bringup.conversions import map_to_occupancy_grid, occupancy_grid_to_map
    from ntuhr_bringup.runtime import QOS_LATCHED
    from ntuhr_common.types import OccupancyMap

    node, ex = _node(ros_context, "map_source")
    pub = node.create_publisher(OccupancyGrid, "/map", QOS_LATCHED)
    grid = OccupancyMap(np.arange(12, dtype=np.int8).reshape(3, 4), 0.05, origin_x=1.0)
    pub.publish(map_to_occupancy_grid(grid))  # before the recorder exists: only latching delivers it
    bag = tmp_path / "map"
    rec = processes.start(NTUHR + ["bag", "record", "-o", str(bag), "--storage", "sqlite3", "/map"], process_env)
    wait_for(lambda: pub.get_subscription_count() > 0, 20, "the recorder to subscribe")
    # the latched sample travels after matching; the recorder says when it has written it
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(line) for line in rec.stdout], daemon=True).start()
    wait_for(lambda: any("first message on /map" in line for line in list(lines)), 20,
             "the recorder to write the latched /map")
    rec.send_signal(signal.SIGINT)
    rec.wait(timeout=20)
    out = "".join(lines)
    assert rec.returncode == 0, out
    assert bag_info(bag)["storage"] == "sqlite3"
    msgtype, qos = bag_topics(bag)["/map"]
    assert msgtype == "nav_msgs/msg/OccupancyGrid" and qos.transient_local and qos.reliable
    from rclpy.serialization import deserialize_message

    (m,) = list(read_messages(bag))
    back = occupancy_grid_to_map(deserialize_message(m.data, OccupancyGrid))
    np.testing.assert_array_equal(back.data, grid.data)
    node.destroy_node()


def _write_bag(path: Path, n: int, rng: np.random.Generator) -> list[tuple[int, object]]:
    from rclpy.serialization import serialize_message

    from ntuhr_bringup.bags import BagWriter
    from ntuhr_bringup.conversions import ns_to_stamp, pose2d_to_pose_stamped
    from ntuhr_common.types import Pose2D

    t = 1_700_000_000_000_000_000
    sent = []
    with BagWriter(path) as w:
        for i in range(n):
            t += int(rng.uniform(5e6, 40e6))  # 5..40 ms apart
            msg = pose2d_to_pose_stamped(Pose2D(float(i), -0.5 * i, 0.01 * i), "map", ns_to_stamp(t))
            w.write("/goal_pose", "geometry_msgs/msg/PoseStamped", t, serialize_message(msg))
            sent.append((t, msg))
    return sent


def test_play_reproduces_content_and_timing(ros_context, processes, process_env, tmp_path):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy


    bag = tmp_path / "goals"
    sent = _write_bag(bag, 150, np.random.default_rng(3))
    node, ex = _node(ros_context, "goal_sink")
    got: list[tuple[float, PoseStamped]] = []
    # keep every sample, as a recorder does: DDS receives on its own threads while this
    # process's executor may not run for a while on a loaded machine, and a depth-10 reader
    # (the old QOS_DEFAULT here) dropped what came in meanwhile: the player publishes ~44 a
    # second, so a stall of 0.25 s lost messages and the wait for all of them timed out
    # (reproduced by stopping this process for 0.3 s mid-play: 145 of 150; with KEEP_ALL 150,
    # also with a 1 s stop)
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    # the pace is read from when DDS received each message (its receive timestamp), not when
    # this process's executor got round to the callback: a stall here is not the player's
    node.create_subscription(PoseStamped, "/goal_pose",
                             lambda m, info: got.append((info["received_timestamp"] * 1e-9, m)), qos)
    play = processes.start(NTUHR + ["bag", "play", str(bag), "--wait-for-subscribers", "20"], process_env)
    spin_until(ex, lambda: len(got) == len(sent) or play.poll() is not None and len(got) >= len(sent), 40, "all messages")
    spin_until(ex, lambda: play.poll() is not None, 20, "the player to exit")
    assert play.returncode == 0, play.stdout.read()
    assert [m for _, m in got] == [m for _, m in sent]  # compare messages, not bytes
    t_bag = np.array([t for t, _ in sent], dtype=np.float64) / 1e9
    t_got = np.array([t for t, _ in got])
    # the pace, not the transport's constant latency: offsets relative to their median
    offsets = t_got - t_bag
    errors = np.abs(offsets - np.median(offsets))
    assert np.median(errors) < 0.005, f"median timing error {np.median(errors) * 1e3:.2f} ms"
    node.destroy_node()


def test_info_json_and_bad_input(tmp_path):
    bag = tmp_path / "goals"
    _write_bag(bag, 5, np.random.default_rng(0))
    out = subprocess.run(NTUHR + ["bag", "info", str(bag), "--json"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert info["message_count"] == 5 and info["topics"]["/goal_pose"]["count"] == 5
    assert info["version"] == 9
    missing = subprocess.run(NTUHR + ["bag", "play", str(tmp_path / "nope")], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2
    assert missing.stderr.strip().count("\n") == 0 and "does not exist" in missing.stderr
    not_a_bag = tmp_path / "empty"
    not_a_bag.mkdir()
    res = subprocess.run(NTUHR + ["bag", "info", str(not_a_bag)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "not a rosbag2 bag" in res.stderr
    res = subprocess.run(NTUHR + ["bag", "record", "-o", str(tmp_path / "x")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "name the topics to record" in res.stderr
    res = subprocess.run(NTUHR + ["bag", "record", "-o", str(bag), "/a"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "exists already" in res.stderr
