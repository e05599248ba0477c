"""Record live topics into a bag, and play a bag back onto the graph (rclpy side).

The recorder subscribes with ``raw=True`` (no deserialisation) and a KEEP_ALL profile. The
topics of the interface contract (``bags.CONTRACT_TOPICS``) among the requested ones are
subscribed at once, with their contract type and QoS (reliable; transient_local for the
latched ``/map``, ``/plan``, ``/footsteps``), so that the first messages of a publisher that
appears later are not lost to discovery; every other topic is subscribed when discovery
(every ``discovery_period_s``) shows a publisher, with the QoS its publishers offer. Either
way the subscription is made to match every publisher: a best-effort or a volatile
publisher makes the recorder re-subscribe best-effort or volatile (a latched ``/map`` from
volatile publishers cannot be latched). The callbacks only stamp each message and put it on
a bounded queue (``max_queue_messages``, ``max_queue_bytes``); a writer thread empties it into
the bag, which it flushes about every second (``BagWriter.flush``), so a stall of the disk
does not make the subscriptions fall behind publishers that keep only 5-10 samples. What the
recorder cannot keep (queue full, a write that failed) is counted per topic, reported on
``/diagnostics`` and in the summary at exit. A write that fails (a full disk) stops the
recording: the bag is closed as far as the disk allows (``failure`` says why), and what was
flushed stays recoverable (``ntuhr bag recover``). On SIGINT/SIGTERM the queue is drained and
the bag closed, so an interrupted recording stays readable. The player publishes the
stored bytes at their recorded times (scaled by ``rate``), with each topic's recorded QoS,
optionally publishing ``/clock``.
"""

from __future__ import annotations

import collections
import importlib
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from ntuhr_bringup.bags import (
    CONTRACT_TOPICS,
    BagError,
    BagWriteError,
    BagWriter,
    TopicQos,
    bag_topics,
    read_messages,
    typestore,
)
from ntuhr_bringup.conversions import ns_to_stamp
from ntuhr_bringup.runtime import Diagnostics


def import_message_type(msgtype: str):
    """``"sensor_msgs/msg/Image"`` -> the rclpy message class; BagError if not installed."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise BagError(f"message type {msgtype!r} is not installed here") from None


def _qos_for(tq: TopicQos, *, subscriber: bool) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if subscriber else HistoryPolicy.KEEP_LAST,
        depth=1000 if subscriber else max(tq.depth, 10 if not tq.transient_local else 1),
        reliability=ReliabilityPolicy.RELIABLE if tq.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if tq.transient_local else DurabilityPolicy.VOLATILE,
    )


def publishers_qos(infos) -> tuple[TopicQos, TopicQos]:
    """(what a subscription must request to match all these publishers, what to store as offered).

    A reader matches a writer only if it asks no more than the writer offers: reliable only if
    every publisher is reliable, transient_local only if every one is. The bag keeps the
    strongest offer (any reliable, any transient_local), which serves every subscriber on
    playback and latches a ``/map`` that one of the publishers latched.
    """
    reliable = [i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos]
    latched = [i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos]
    depth = max(1, max(int(i.qos_profile.depth) for i in infos))
    return (
        TopicQos(reliable=all(reliable), transient_local=all(latched), depth=depth),
        TopicQos(reliable=any(reliable), transient_local=any(latched), depth=depth),
    )


def _qos_name(tq: TopicQos) -> str:
    return f"{'reliable' if tq.reliable else 'best_effort'}, {'transient_local' if tq.transient_local else 'volatile'}"


class Recorder(Node):
    """Subscribes to the chosen topics (or all) and writes them to a bag.

    Contract topics are subscribed at construction, the others as they appear.
    """

    def __init__(
        self,
        output: Path,
        topics: Sequence[str] | None,
        *,
        storage: str = "mcap",
        discovery_period_s: float = 0.25,
        flush_period_s: float = 1.0,
        max_queue_messages: int = 100_000,
        max_queue_bytes: int = 1 << 30,
        **kwargs,
    ) -> None:
        super().__init__("ntuhr_bag_recorder", **kwargs)
        if not (max_queue_messages >= 1 and max_queue_bytes >= 1):
            raise BagError(f"queue bounds {max_queue_messages} messages, {max_queue_bytes} bytes must be >= 1")
        self._writer = BagWriter(output, storage, flush_period_s=flush_period_s)
        self.output = Path(output)
        self._wanted = set(topics) if topics else None
        self._subs: dict[str, object] = {}
        self._sub_qos: dict[str, TopicQos] = {}  # what each subscription requests
        self._offered: dict[str, TopicQos] = {}  # what the bag stores as the topic's offered QoS
        self._types: dict[str, str] = {}
        self._warned: set[str] = set()
        self._seen: set[str] = set()  # topics whose publishers the recorder has seen
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}  # messages written, per topic
        self.received: dict[str, int] = {}  # messages handed to the recorder, per topic (kept or not)
        self.dropped: dict[str, int] = {}  # not kept: the queue was full
        self.unwritten: dict[str, int] = {}  # not kept: the write failed, or came after a failure
        self.failure = ""  # why writing stopped ("" = it did not)
        self.skipped: dict[str, str] = {}
        self._closed = False
        self._queue: collections.deque[tuple[str, str, int, bytes]] = collections.deque()
        self._queued_bytes = 0
        self._max_queue = (int(max_queue_messages), int(max_queue_bytes))
        self._qcond = threading.Condition()
        self._closing = False
        self._drop_reported = 0.0
        self.diag = Diagnostics(self)
        self.diag.ok(f"recording into {self.output}", written=0)
        self._thread = threading.Thread(target=self._write_loop, name="bag-writer", daemon=True)
        self._thread.start()
        self._subscribe_contract_topics()
        self._discover()
        self._timer = self.create_timer(discovery_period_s, self._discover)

    # ------------------------------------------------------------------ subscriptions
    def _subscribe(self, topic: str, msgtype: str, cls, qos: TopicQos) -> None:
        self._subs[topic] = self.create_subscription(
            cls, topic, self._make_callback(topic, msgtype), _qos_for(qos, subscriber=True), raw=True
        )
        self._sub_qos[topic] = qos

    def _subscribe_contract_topics(self) -> None:
        for topic, (msgtype, tq) in CONTRACT_TOPICS.items():
            if self._wanted is not None and topic not in self._wanted:
                continue
            try:
                cls = import_message_type(msgtype)
            except BagError:
                continue  # left to discovery, which says why it is not recorded
            if msgtype not in typestore().fielddefs:
                continue
            self._types[topic] = msgtype
            self._offered[topic] = tq
            self._subscribe(topic, msgtype, cls, tq)
            self.get_logger().info(f"subscribed {topic} ({msgtype}, {_qos_name(tq)}) before its publishers")

    def _ensure_topic_locked(self, topic: str) -> None:
        """The bag's connection for ``topic``, made if it has none yet (``self._lock`` held)."""
        if not self._writer.has_topic(topic):
            self._writer.add_topic(topic, self._types[topic], self._offered[topic])
            self.counts.setdefault(topic, 0)

    def _add_topic(self, topic: str) -> bool:
        """The bag's connection for ``topic``; False (and the topic skipped) if it cannot have one."""
        try:
            with self._lock:
                self._ensure_topic_locked(topic)
        except BagError as exc:
            self.skipped[topic] = str(exc)
            self.get_logger().warn(f"not recording {topic}: {exc}")
            return False
        return True

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.get_logger().warn(text)

    def _follow_publishers(self, topic: str, types: list[str]) -> None:
        """A subscribed topic's publishers now: the bag gets its connection (a contract topic's
        first publisher), and the subscription is weakened if one of them would not match."""
        msgtype = self._types[topic]
        if types != [msgtype]:
            self._warn_once(
                f"type {topic} {types}",
                f"{topic} is published as {types}: only {msgtype} (the contract's type) is recorded",
            )
        infos = [i for i in self.get_publishers_info_by_topic(topic) if i.topic_type == msgtype]
        if not infos:
            return
        need, offered = publishers_qos(infos)
        if topic not in self._seen:  # its first publisher: the line users wait for, as for other topics
            self._seen.add(topic)
            self.get_logger().info(f"recording {topic} ({msgtype})")
        if not self._writer.has_topic(topic):
            self._offered[topic] = offered  # the publishers' own offer goes into the bag
            if not self._add_topic(topic):
                return
        have = self._sub_qos[topic]
        weaker = TopicQos(
            reliable=have.reliable and need.reliable,
            transient_local=have.transient_local and need.transient_local,
            depth=have.depth,
        )
        if weaker != have:
            # the old subscription does not match some publisher; the new one matches them all
            # (a message arriving while they are swapped can be lost)
            self.destroy_subscription(self._subs.pop(topic))
            self._subscribe(topic, msgtype, import_message_type(msgtype), weaker)
            self.get_logger().warn(f"re-subscribed {topic} {_qos_name(weaker)} to match its publishers")

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.skipped:
                continue
            if topic in self._subs:
                self._follow_publishers(topic, list(types))
                continue
            if self._wanted is not None and topic not in self._wanted:
                continue
            if self._wanted is None and topic in ("/parameter_events", "/rosout"):
                continue
            if len(types) != 1:
                self.skipped[topic] = f"several types {types}"
                continue
            msgtype = types[0]
            try:
                cls = import_message_type(msgtype)
            except BagError as exc:
                self.skipped[topic] = str(exc)
                self.get_logger().warn(f"not recording {topic}: {exc}")
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            need, offered = publishers_qos(infos)
            self._types[topic] = msgtype
            self._offered[topic] = offered
            if not self._add_topic(topic):
                continue
            self._subscribe(topic, msgtype, cls, need)
            self._seen.add(topic)
            self.get_logger().info(f"recording {topic} ({msgtype})")

    def _make_callback(self, topic: str, msgtype: str) -> Callable[[bytes], None]:
        def callback(data: bytes) -> None:
            t_ns = time.time_ns()
            with self._qcond:
                if self._closed:
                    return
                self.received[topic] = self.received.get(topic, 0) + 1
                if self.failure:
                    self.unwritten[topic] = self.unwritten.get(topic, 0) + 1
                    return
                n, nbytes = self._max_queue
                if len(self._queue) >= n or self._queued_bytes + len(data) > nbytes:
                    self.dropped[topic] = self.dropped.get(topic, 0) + 1
                    dropped = self.dropped[topic]
                else:
                    self._queue.append((topic, msgtype, t_ns, data))
                    self._queued_bytes += len(data)
                    self._qcond.notify()
                    return
            if dropped == 1 or dropped % 1000 == 0:
                self.get_logger().warn(f"{topic}: the write queue is full: {dropped} messages dropped so far")
            self.diag.count("dropped_queue_full")
            now = time.monotonic()
            if now - self._drop_reported >= 1.0:  # the recorder may record its own /diagnostics
                self._drop_reported = now
                self.diag.warn(f"dropped {sum(self.dropped.values())} messages (write queue full)")

        return callback

    def _write_loop(self) -> None:
        """Empty the queue into the bag, flushing about every ``flush_period_s``."""
        period = self._writer.flush_period_s
        while True:
            with self._qcond:
                if not self._queue and not self._closing:
                    self._qcond.wait(timeout=period / 2)
                if not self._queue:
                    if self._closing:
                        return
                    batch = []
                else:
                    batch = list(self._queue)
                    self._queue.clear()
                    self._queued_bytes = 0
            done, in_write = 0, False
            try:
                for topic, msgtype, t_ns, data in batch:
                    done += 1
                    if topic in self.skipped or not self._add_topic(topic):  # a contract topic's first message makes its connection
                        self.unwritten[topic] = self.unwritten.get(topic, 0) + 1
                        continue
                    with self._lock:
                        in_write = True
                        self._writer.write(topic, msgtype, t_ns, data)
                        in_write = False
                        self.counts[topic] += 1
                        first = self.counts[topic] == 1
                    if first:  # what a script waits for before starting what the bag must see from its start
                        self.get_logger().info(f"first message on {topic}")
                with self._lock:
                    self._writer.flush_if_due()
            except BagWriteError as exc:  # a full disk: the message being written is lost too
                self._fail(exc, batch[done - 1:] if in_write else batch[done:])
                return

    def _fail(self, exc: Exception, lost: list[tuple[str, str, int, bytes]]) -> None:
        """A write failed (a full disk): count what is lost, stop, close the bag as far as possible."""
        with self._qcond:
            self.failure = str(exc)
            for topic, *_ in [*lost, *self._queue]:
                self.unwritten[topic] = self.unwritten.get(topic, 0) + 1
            self._queue.clear()
            self._queued_bytes = 0
        self.get_logger().error(f"{self.failure}: recording stopped")
        self.diag.count("write_failures")
        self.diag.error(f"{self.failure}: recording stopped", written=self.total)
        self._close_writer()

    def _close_writer(self) -> None:
        with self._lock:
            try:
                self._writer.close()
            except BagWriteError as exc:
                why = self.failure or str(exc)
                self.failure = (
                    f"{why}; the bag could not be closed: `ntuhr bag recover {self.output}` rebuilds it "
                    f"from the {self._writer.flushed} messages flushed"
                )

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    @property
    def lost(self) -> int:
        """Messages received but not kept (queue full, write failure)."""
        return sum(self.dropped.values()) + sum(self.unwritten.values())

    def close(self) -> None:
        """Write what is queued, close the bag (once; later messages are ignored)."""
        with self._qcond:
            if self._closed:
                return
            self._closed = True
            self._closing = True
            self._qcond.notify_all()
        self._thread.join()
        if not self.failure:
            self._close_writer()
        lost = self.lost
        text = f"closed {self.output}: {self.total} messages written, {lost} not kept"
        if self.failure:
            self.diag.error(self.failure, written=self.total, not_kept=lost)
        elif lost:
            self.diag.warn(text, written=self.total, not_kept=lost)
        else:
            self.diag.ok(text, written=self.total, not_kept=0)

    shutdown = close  # run by the node runner on exit


class Player(Node):
    """Publishes a bag's messages at their recorded pace."""

    def __init__(
        self,
        bag: Path,
        *,
        rate: float = 1.0,
        loop: bool = False,
        clock: bool = False,
        topics: Sequence[str] | None = None,
        wait_for_subscribers_s: float = 0.0,
        **kwargs,
    ) -> None:
        super().__init__("ntuhr_bag_player", **kwargs)
        if not (rate > 0):
            raise ValueError(f"--rate {rate} must be positive")
        self.bag = Path(bag)
        self.rate = rate
        self.loop = loop
        self.topics = list(topics) if topics else None
        self.wait_for_subscribers_s = wait_for_subscribers_s
        self.published = 0
        self.timing_errors_s: list[float] = []
        self._stop = threading.Event()
        self._pubs = {}
        present = bag_topics(self.bag)
        absent = [t for t in self.topics or [] if t not in present]
        if absent:
            raise BagError(f"{', '.join(absent)} not in {self.bag}")
        for topic, (msgtype, tq) in present.items():
            if self.topics is not None and topic not in self.topics:
                continue
            cls = import_message_type(msgtype)
            self._pubs[topic] = self.create_publisher(cls, topic, _qos_for(tq, subscriber=False))
        self._clock_pub = self.create_publisher(Clock, "/clock", 10) if clock else None

    def stop(self) -> None:
        self._stop.set()

    def _wait_subscribers(self) -> None:
        if self.wait_for_subscribers_s <= 0:
            return
        deadline = time.monotonic() + self.wait_for_subscribers_s
        while time.monotonic() < deadline and not self._stop.is_set():
            if all(p.get_subscription_count() > 0 for p in self._pubs.values()):
                return
            time.sleep(0.02)

    def _publish_clock(self, t_ns: int) -> None:
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=ns_to_stamp(t_ns)))

    def play(self) -> int:
        """Play once (or until stopped when looping); return the number of messages published."""
        self._wait_subscribers()
        while not self._stop.is_set():
            t0_bag = None
            t0_wall = time.monotonic()
            for msg in read_messages(self.bag, self._pubs.keys()):
                if self._stop.is_set():
                    break
                if t0_bag is None:
                    t0_bag = msg.t_ns
                    t0_wall = time.monotonic()
                due = t0_wall + (msg.t_ns - t0_bag) / 1e9 / self.rate
                while True:
                    now = time.monotonic()
                    if now >= due or self._stop.is_set():
                        break
                    if self._clock_pub is not None:
                        # keep /clock moving through gaps (every 20 ms of wall time)
                        bag_now = t0_bag + int((now - t0_wall) * self.rate * 1e9)
                        self._publish_clock(bag_now)
                        time.sleep(min(0.02, due - now))
                    else:
                        time.sleep(min(0.05, max(0.0, due - now - 0.0005)))
                self._publish_clock(msg.t_ns)
                self._pubs[msg.topic].publish(msg.data)
                self.timing_errors_s.append(time.monotonic() - due)
                self.published += 1
            if not self.loop or t0_bag is None:  # nothing to play: looping would only spin
                break
        for p in self._pubs.values():
            p.wait_for_all_acked(rclpy.duration.Duration(seconds=2.0))
        return self.published
