"""The recorder's write queue: a stalled disk costs no message while the queue has room,
and what it cannot keep is counted (per topic, on /diagnostics), never dropped silently."""

from __future__ import annotations

import threading
import time

import pytest

pytestmark = pytest.mark.node

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from ntuhr_bringup.bag_ros import Recorder  # noqa: E402
from ntuhr_bringup.bags import BagWriter, read_messages  # noqa: E402
from ntuhr_bringup.runtime import QOS_DEFAULT, QOS_SENSOR  # noqa: E402
from tests.helpers import spin_until  # noqa: E402


def _odom(i: int) -> Odometry:
    m = Odometry()
    m.pose.pose.position.x = float(i)
    return m


class Rig:
    def __init__(self, ctx, bag, **kw) -> None:
        self.rec = Recorder(bag, ["/odom", "/diagnostics"], context=ctx, **kw)
        self.src = rclpy.create_node("fast_source", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.rec)
        self.ex.add_node(self.src)
        self.pub = self.src.create_publisher(Odometry, "/odom", QOS_SENSOR)  # keeps 5 samples
        self.diags: list[DiagnosticArray] = []
        self.src.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, QOS_DEFAULT)
        spin_until(self.ex, lambda: self.pub.get_subscription_count() > 0, 20, "the recorder to match")

    def received(self) -> int:
        """/odom messages the recorder's callback has been handed (kept or not)."""
        return self.rec.received.get("/odom", 0)

    def publish_fast(self, n: int) -> None:
        """``n`` messages as fast as the recorder's callback takes them. The publisher keeps 5
        samples: on a loaded machine a burst faster than the executor spins is lost in DDS,
        before any recorder sees it; what is under test is what the recorder does with every
        message it is handed while its disk stalls."""
        for i in range(n):
            self.pub.publish(_odom(i))
            spin_until(self.ex, lambda i=i: self.received() > i, 10, f"the recorder's callback for message {i}")

    def close(self) -> None:
        self.rec.close()
        self.ex.shutdown()
        self.rec.destroy_node()
        self.src.destroy_node()


def _stall(monkeypatch, gate: threading.Event) -> None:
    real = BagWriter.write

    def slow(self, topic, *a, **k):
        if topic == "/odom":
            gate.wait(20)  # the disk stalls until the test releases it
        return real(self, topic, *a, **k)

    monkeypatch.setattr(BagWriter, "write", slow)


def test_a_stalled_disk_loses_nothing_while_the_queue_has_room(ros_context, tmp_path, monkeypatch):
    gate = threading.Event()
    _stall(monkeypatch, gate)
    rig = Rig(ros_context, tmp_path / "bag")
    try:
        rig.publish_fast(500)
        # the disk stalled all along: every message was handed over, none written, none dropped
        assert rig.received() == 500 and rig.rec.counts.get("/odom", 0) == 0 and not rig.rec.dropped
        time.sleep(0.2)
        gate.set()
        spin_until(rig.ex, lambda: rig.rec.counts.get("/odom") == 500, 20, f"500 written, got {rig.rec.counts}")
        assert rig.rec.lost == 0
    finally:
        gate.set()
        rig.close()
    xs = [m for m in read_messages(tmp_path / "bag", ["/odom"])]
    assert len(xs) == 500


def test_what_the_queue_cannot_hold_is_counted_and_reported(ros_context, tmp_path, monkeypatch):
    gate = threading.Event()
    _stall(monkeypatch, gate)
    rig = Rig(ros_context, tmp_path / "bag", max_queue_messages=50)
    try:
        rig.publish_fast(300)
        assert rig.received() == 300

        def reported() -> bool:
            return any(kv.key == "dropped_queue_full" and int(kv.value) > 0
                       for d in rig.diags for s in d.status if s.name == "ntuhr_bag_recorder" for kv in s.values)

        spin_until(rig.ex, reported, 10, "the drop counter on /diagnostics")
        gate.set()
        spin_until(rig.ex, lambda: not rig.rec._queue, 20, "the queue to drain")
    finally:
        gate.set()
        rig.close()
    written, dropped = rig.rec.counts.get("/odom", 0), rig.rec.dropped.get("/odom", 0)
    assert dropped > 0 and written + dropped == 300 and rig.rec.lost == sum(rig.rec.dropped.values())
