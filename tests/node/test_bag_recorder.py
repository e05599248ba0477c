"""The recorder (``ntuhr bag record``, ``ntuhr bringup --record``) in-process: contract topics
are subscribed before their publishers exist, every subscription matches its publishers."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.node

import rclpy  # noqa: E402
from nav_msgs.msg import OccupancyGrid, Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from ntuhr_bringup.bag_ros import Recorder  # noqa: E402
from ntuhr_bringup.bags import bag_topics, read_messages  # noqa: E402
from ntuhr_bringup.conversions import (  # noqa: E402
    array_to_image,
    map_to_occupancy_grid,
    ns_to_stamp,
    stamp_to_ns,
)
from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_LATCHED, QOS_SENSOR  # noqa: E402
from ntuhr_common.types import OccupancyMap  # noqa: E402
from tests.helpers import spin_until  # noqa: E402

N = 40


class Rig:
    def __init__(self, ctx, bag, topics) -> None:
        self.rec = Recorder(bag, topics, context=ctx)
        self.src = rclpy.create_node("late_source", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.rec)
        self.ex.add_node(self.src)

    def spin_until(self, predicate, what: str) -> None:
        spin_until(self.ex, predicate, 20, what)

    def close(self) -> None:
        self.rec.close()
        self.ex.shutdown()
        self.rec.destroy_node()
        self.src.destroy_node()


def _odom(i: int) -> Odometry:
    m = Odometry()
    m.header.stamp = ns_to_stamp(1000 + i)
    m.header.frame_id = "odom"
    m.pose.pose.position.x = 0.01 * i
    return m


def test_late_publishers_of_contract_topics_lose_no_first_message(ros_context, tmp_path):
    bag = tmp_path / "late"
    rig = Rig(ros_context, bag, ["/odom", "/depth", "/map", "/chatter"])
    try:
        for _ in range(5):  # the recorder runs (discovers) before anybody publishes
            rig.ex.spin_once(timeout_sec=0.01)
        # publishers that appear after the recorder and publish at once, as a node starting up does
        odom = rig.src.create_publisher(Odometry, "/odom", QOS_DEFAULT)
        depth = rig.src.create_publisher(Image, "/depth", QOS_SENSOR)
        for i in range(N):
            odom.publish(_odom(i))
            depth.publish(array_to_image(np.full((4, 6), i, np.float32), "32FC1", stamp=ns_to_stamp(1000 + i)))
        grid = OccupancyMap(np.arange(12, dtype=np.int8).reshape(3, 4), 0.05)
        rig.src.create_publisher(OccupancyGrid, "/map", QOS_LATCHED).publish(map_to_occupancy_grid(grid))
        # a topic outside the contract is still found by discovery
        chatter = rig.src.create_publisher(String, "/chatter", QOS_DEFAULT)
        rig.spin_until(lambda: chatter.get_subscription_count() > 0, "the recorder to discover /chatter")
        chatter.publish(String(data="late"))
        expected = {"/odom": N, "/depth": N, "/map": 1, "/chatter": 1}
        rig.spin_until(lambda: rig.rec.counts == expected, f"{expected}, recorded {rig.rec.counts}")
    finally:
        rig.close()
    msgs = list(read_messages(bag))
    got = {t: [m for m in msgs if m.topic == t] for t in expected}
    assert [stamp_to_ns(deserialize_message(m.data, Odometry).header.stamp) for m in got["/odom"]] == [
        1000 + i for i in range(N)
    ]
    assert [stamp_to_ns(deserialize_message(m.data, Image).header.stamp) for m in got["/depth"]] == [
        1000 + i for i in range(N)
    ]
    topics = bag_topics(bag)
    assert set(topics) == set(expected)  # no connection for a topic nobody published
    assert topics["/map"][0] == "nav_msgs/msg/OccupancyGrid" and topics["/map"][1].transient_local
    assert topics["/odom"][1].reliable and not topics["/odom"][1].transient_local


def test_the_recorder_follows_publishers_that_offer_less_than_the_contract(ros_context, tmp_path):
    """A best-effort camera and a volatile /map match no reliable, transient_local reader: the
    recorder re-subscribes so that it matches them, and the bag keeps what they offered."""
    bag = tmp_path / "weaker"
    rig = Rig(ros_context, bag, None)  # --all
    try:
        best_effort = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
        volatile = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
        img = rig.src.create_publisher(Image, "/stereo/left/image_raw", best_effort)
        grid = rig.src.create_publisher(OccupancyGrid, "/map", volatile)
        rig.spin_until(lambda: img.get_subscription_count() > 0 and grid.get_subscription_count() > 0,
                       "the recorder to match the best-effort and the volatile publisher")
        img.publish(array_to_image(np.zeros((4, 6, 3), np.uint8), "rgb8"))
        grid.publish(map_to_occupancy_grid(OccupancyMap(np.zeros((3, 4), np.int8), 0.05)))
        rig.spin_until(lambda: rig.rec.counts.get("/stereo/left/image_raw") == 1 and rig.rec.counts.get("/map") == 1,
                       f"one image and one map, recorded {rig.rec.counts}")
    finally:
        rig.close()
    topics = bag_topics(bag)
    assert not topics["/stereo/left/image_raw"][1].reliable
    assert not topics["/map"][1].transient_local
