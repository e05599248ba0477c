"""A recorder killed mid-bag loses nothing it flushed (``ntuhr bag recover``); a recorder whose
disk fills up closes the bag and exits 1 with one line."""

from __future__ import annotations

import errno
import json
import signal
import subprocess
import sys
import threading
import time

import pytest

from tests.helpers import spin_until

pytestmark = [pytest.mark.faults, pytest.mark.replay]

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]


def _odom(i: int):
    from nav_msgs.msg import Odometry

    from ntuhr_bringup.conversions import ns_to_stamp

    m = Odometry()
    m.header.stamp = ns_to_stamp(1_000_000_000 + i)
    m.header.frame_id = "odom"
    m.pose.pose.position.x = float(i)
    return m


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_recorder_killed_mid_bag_is_recovered_with_all_it_flushed(ros_context, processes, process_env, tmp_path, storage):
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import deserialize_message

    from ntuhr_bringup.bags import read_messages
    from ntuhr_bringup.conversions import stamp_to_ns
    from ntuhr_bringup.runtime import QOS_DEFAULT

    node = rclpy.create_node("odom_source", context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(node)
    pub = node.create_publisher(Odometry, "/odom", QOS_DEFAULT)
    bag = tmp_path / "bag"
    rec = processes.start(NTUHR + ["bag", "record", "-o", str(bag), "--storage", storage, "/odom"], process_env)
    spin_until(ex, lambda: pub.get_subscription_count() > 0, 30, "the recorder to subscribe /odom")
    before = 300
    for i in range(before):  # phase 1: all delivered, then more than a flush period passes
        pub.publish(_odom(i))
        if i % 10 == 9:
            assert pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
    time.sleep(2.5)  # the recorder's flush period is 1 s: these are on disk now
    for i in range(before, before + 200):  # phase 2: killed while these arrive
        pub.publish(_odom(i))
        if i == before + 100:
            rec.send_signal(signal.SIGKILL)
    rec.wait(timeout=10)
    node.destroy_node()

    res = subprocess.run(NTUHR + ["bag", "recover", str(bag), "--json"], env=process_env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    got = [int(deserialize_message(m.data, Odometry).pose.pose.position.x) for m in read_messages(bag)]
    stamps = [stamp_to_ns(deserialize_message(m.data, Odometry).header.stamp) for m in read_messages(bag)]
    assert got[:before] == list(range(before)), "a message flushed before the kill is missing"
    assert got == list(range(len(got)))  # what came after is a whole prefix: no gap, no copy
    assert stamps == [1_000_000_000 + i for i in got]
    assert report["message_count"] == len(got)

    info = subprocess.run(NTUHR + ["bag", "info", str(bag), "--json"], env=process_env,
                          capture_output=True, text=True, timeout=60)
    assert info.returncode == 0 and json.loads(info.stdout)["topics"]["/odom"]["count"] == len(got)
    play = subprocess.run(NTUHR + ["bag", "play", str(bag), "--rate", "50"], env=process_env,
                          capture_output=True, text=True, timeout=60)
    assert play.returncode == 0 and f"played {len(got)} messages" in play.stderr, play.stderr


def test_a_full_disk_closes_the_bag_and_exits_1_with_one_line(ros_context, domain_id, tmp_path, monkeypatch, capsys):
    """In process: the storage's write raises ENOSPC after 20 messages."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rosbags.rosbag2 import Writer

    from ntuhr_bringup.bags import bag_info
    from ntuhr_bringup.cli import main
    from ntuhr_bringup.runtime import QOS_DEFAULT

    real = Writer.write
    written = []

    def write(self, conn, t, data):
        if len(written) >= 20:
            raise OSError(errno.ENOSPC, "No space left on device")
        written.append(t)
        return real(self, conn, t, data)

    monkeypatch.setattr(Writer, "write", write)
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))  # the command's own rclpy context
    node = rclpy.create_node("odom_source", context=ros_context)
    pub = node.create_publisher(Odometry, "/odom", QOS_DEFAULT)
    stop = threading.Event()

    def publish():
        i = 0
        while not stop.is_set():
            pub.publish(_odom(i))
            i += 1
            time.sleep(0.005)

    t = threading.Thread(target=publish, daemon=True)
    t.start()
    bag = tmp_path / "bag"
    try:
        code = main(["bag", "record", "-o", str(bag), "/odom", "--duration", "30"])
    finally:
        stop.set()
        t.join()
        node.destroy_node()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err[-1].startswith("ntuhr bag: error: writing") and "No space left on device" in err[-1], err
    assert any(line.startswith("could not keep") for line in err), err
    assert bag_info(bag)["message_count"] == 20  # closed: the summary and metadata.yaml are there
