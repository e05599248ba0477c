"""rosbag2 bags written and read with ``rosbags`` (no rclpy here).

Bags are rosbag2 with metadata version 9 (what Jazzy's ``ros2 bag`` reads), MCAP by default
and sqlite3 on request. Messages are stored as the CDR bytes rclpy gives
(``serialize_message`` or a ``raw=True`` subscription), with the Jazzy type store's message
definitions and type hashes, and with the QoS profile each topic was offered with, so that a
real ``ros2 bag play`` latches ``/map`` (transient_local) just as our player does.

Crash safety: :meth:`BagWriter.flush` (called by :meth:`BagWriter.write` about every
``flush_period_s``) ends the pending MCAP chunk, writes it and fsyncs the file, or commits
the sqlite3 transaction. metadata.yaml and the MCAP summary are written only at close, so a
recorder killed mid-bag leaves a file whose flushed chunks :mod:`ntuhr_bringup.bag_recover`
turns back into a whole bag (``ntuhr bag recover DIR``).
"""

from __future__ import annotations

import os
import sqlite3
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
METADATA_VERSION = 9
_TYPESTORE = None


class BagError(Exception):
    """A bag that cannot be written or read: the text names the path and the reason."""


class BagWriteError(BagError):
    """Writing to an open bag failed (a full disk, an I/O error): the bag must be closed."""


#: what a storage raises when the disk fails it (sqlite3 reports a full disk as its own error)
_WRITE_ERRORS = (OSError, sqlite3.Error)


def typestore():
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


@dataclass(frozen=True)
class TopicQos:
    """The part of a QoS profile a bag keeps (rosbag2 ``offered_qos_profiles``)."""

    reliable: bool = True
    transient_local: bool = False
    depth: int = 10
    keep_all: bool = False

    def to_rosbags(self) -> Qos:
        infinite = QosTime(sec=0x7FFFFFFF, nsec=0xFFFFFFFF)
        return Qos(
            history=QosHistory.KEEP_ALL if self.keep_all else QosHistory.KEEP_LAST,
            depth=self.depth,
            reliability=QosReliability.RELIABLE if self.reliable else QosReliability.BEST_EFFORT,
            durability=QosDurability.TRANSIENT_LOCAL if self.transient_local else QosDurability.VOLATILE,
            deadline=infinite,
            lifespan=infinite,
            liveliness=QosLiveliness.AUTOMATIC,
            liveliness_lease_duration=infinite,
            avoid_ros_namespace_conventions=False,
        )

    @classmethod
    def from_rosbags(cls, qos: Qos) -> TopicQos:
        return cls(
            reliable=qos.reliability != QosReliability.BEST_EFFORT,
            transient_local=qos.durability == QosDurability.TRANSIENT_LOCAL,
            depth=max(1, int(qos.depth)),
            keep_all=qos.history == QosHistory.KEEP_ALL,
        )


#: Topics that are latched by contract (README, "Interface contract").
LATCHED_TOPICS = frozenset({"/map", "/plan", "/footsteps", "/planner/status", "/ntuhr_sim/last_reset",
                            "/robot_description", "/tf_static"})

_SENSOR = TopicQos(reliable=True, transient_local=False, depth=5)
_DEFAULT = TopicQos(reliable=True, transient_local=False, depth=10)
_LATCHED = TopicQos(reliable=True, transient_local=True, depth=1)
_STREAM = TopicQos(reliable=True, transient_local=False, depth=100)

#: The interface contract (README, "Interface contract"): topic -> (type, the QoS its
#: publishers offer: QOS_SENSOR, QOS_DEFAULT or QOS_LATCHED of ``ntuhr_bringup.runtime``).
#: The recorder subscribes these before any publisher appears.
CONTRACT_TOPICS: dict[str, tuple[str, TopicQos]] = {
    "/clock": ("rosgraph_msgs/msg/Clock", _DEFAULT),
    "/joint_states": ("sensor_msgs/msg/JointState", _STREAM),
    "/imu": ("sensor_msgs/msg/Imu", _STREAM),
    "/l_sole/wrench": ("geometry_msgs/msg/WrenchStamped", _STREAM),
    "/r_sole/wrench": ("geometry_msgs/msg/WrenchStamped", _STREAM),
    "/ground_truth/odom": ("nav_msgs/msg/Odometry", _DEFAULT),
    "/ntuhr_sim/last_reset": ("geometry_msgs/msg/PoseStamped", _LATCHED),
    "/odom": ("nav_msgs/msg/Odometry", _DEFAULT),
    "/tf": ("tf2_msgs/msg/TFMessage", _STREAM),
    "/tf_static": ("tf2_msgs/msg/TFMessage", _LATCHED),
    "/robot_description": ("std_msgs/msg/String", _LATCHED),
    "/stereo/left/image_raw": ("sensor_msgs/msg/Image", _SENSOR),
    "/stereo/right/image_raw": ("sensor_msgs/msg/Image", _SENSOR),
    "/stereo/left/camera_info": ("sensor_msgs/msg/CameraInfo", _SENSOR),
    "/stereo/right/camera_info": ("sensor_msgs/msg/CameraInfo", _SENSOR),
    "/joint_commands": ("trajectory_msgs/msg/JointTrajectory", _DEFAULT),
    "/disparity": ("stereo_msgs/msg/DisparityImage", _SENSOR),
    "/depth": ("sensor_msgs/msg/Image", _SENSOR),
    "/points": ("sensor_msgs/msg/PointCloud2", _SENSOR),
    "/map": ("nav_msgs/msg/OccupancyGrid", _LATCHED),
    "/goal_pose": ("geometry_msgs/msg/PoseStamped", _DEFAULT),
    "/plan": ("nav_msgs/msg/Path", _LATCHED),
    "/footsteps": ("visualization_msgs/msg/MarkerArray", _LATCHED),
    "/planner/status": ("std_msgs/msg/String", _LATCHED),
    "/faces": ("visualization_msgs/msg/MarkerArray", _DEFAULT),
    "/faces/image": ("sensor_msgs/msg/Image", _SENSOR),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", _DEFAULT),
}


def default_qos(topic: str) -> TopicQos:
    return TopicQos(transient_local=topic in LATCHED_TOPICS, depth=1 if topic in LATCHED_TOPICS else 10)


class BagWriter:
    """Write CDR messages to a new bag; use as a context manager or call :meth:`close`.

    >>> with BagWriter(tmp / "bag") as w:                          # doctest: +SKIP
    ...     w.write("/map", "nav_msgs/msg/OccupancyGrid", t_ns, cdr, qos=TopicQos(transient_local=True))
    """

    def __init__(self, path: Path | str, storage: str = "mcap", *, flush_period_s: float = 1.0) -> None:
        if storage not in STORAGES:
            raise BagError(f"unknown bag storage {storage!r} (use one of {', '.join(STORAGES)})")
        if not (flush_period_s > 0):
            raise BagError(f"flush period {flush_period_s} s must be positive")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: choose a new output folder")
        self.storage = storage
        self.flush_period_s = float(flush_period_s)
        try:
            self._writer = Writer(self.path, version=METADATA_VERSION, storage_plugin=STORAGES[storage])
            self._writer.open()
        except Exception as exc:  # an unwritable or missing parent folder
            raise BagError(f"cannot create the bag {self.path}: {exc}") from None
        storage_obj = self._writer.storage
        if hasattr(storage_obj, "conn"):
            # a recorder writes from its own thread: the connection may not be bound to this one
            # (every use is serialised by the caller)
            storage_obj.conn.close()
            storage_obj.conn = sqlite3.connect(f"file:{storage_obj.path}", uri=True, check_same_thread=False)
            storage_obj.cursor = storage_obj.conn.cursor()
        self._connections: dict[str, object] = {}
        self.count = 0
        #: messages made durable by the last flush
        self.flushed = 0
        self._last_flush = time.monotonic()

    def add_topic(self, topic: str, msgtype: str, qos: TopicQos | None = None) -> None:
        if topic in self._connections:
            return
        try:
            conn = self._writer.add_connection(
                topic,
                msgtype,
                typestore=typestore(),
                offered_qos_profiles=[(qos or default_qos(topic)).to_rosbags()],
            )
        except Exception as exc:  # unknown type, bad name
            raise BagError(f"cannot record {topic} ({msgtype}): {exc}") from None
        self._connections[topic] = conn

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def write(self, topic: str, msgtype: str, t_ns: int, data: bytes | memoryview, qos: TopicQos | None = None) -> None:
        """Append one message (BagWriteError when the disk is full); flushes when one is due."""
        if topic not in self._connections:
            self.add_topic(topic, msgtype, qos)
        try:
            self._writer.write(self._connections[topic], int(t_ns), data)
        except _WRITE_ERRORS as exc:
            raise BagWriteError(f"writing {self.path} failed: {exc}") from None
        self.count += 1
        self.flush_if_due()

    def flush_if_due(self) -> None:
        if time.monotonic() - self._last_flush >= self.flush_period_s:
            self.flush()

    def flush(self) -> None:
        """Make every message written so far durable (BagWriteError when the disk is full).

        MCAP: the pending chunk is ended and written, the file fsynced. sqlite3: the
        transaction is committed (sqlite syncs its journal on commit).
        """
        self._last_flush = time.monotonic()
        storage = self._writer.storage if self._writer is not None else None
        if storage is None or self.flushed == self.count:
            return
        try:
            if hasattr(storage, "conn"):  # rosbags' Sqlite3Writer
                storage.conn.commit()
            else:  # rosbags' McapWriter: channels and messages go into the pending chunk
                if storage.chunk.msgs:
                    storage.close_chunk()
                storage.bio.flush()
                os.fsync(storage.bio.fileno())
        except _WRITE_ERRORS as exc:
            raise BagWriteError(f"writing {self.path} failed: {exc}") from None
        self.flushed = self.count

    def close(self) -> None:
        """Write the index, the summary and metadata.yaml (BagWriteError when the disk is
        full: what was flushed stays recoverable, see :mod:`ntuhr_bringup.bag_recover`)."""
        if self._writer is not None:
            writer, self._writer = self._writer, None
            try:
                writer.close()
            except BaseException as exc:
                try:
                    writer.abort()  # release the file; the flushed chunks stay on disk
                except _WRITE_ERRORS:
                    pass
                if isinstance(exc, _WRITE_ERRORS):
                    raise BagWriteError(f"closing {self.path} failed: {exc}") from None
                raise
            self.flushed = self.count

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    t_ns: int
    data: bytes
    qos: TopicQos


def _open_reader(path: Path | str) -> Reader:
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path} does not exist")
    if not (path / "metadata.yaml").is_file():
        if path.is_dir() and (any(path.glob("*.mcap")) or any(path.glob("*.db3"))):
            raise BagError(
                f"{path} has no metadata.yaml (its recording did not end cleanly): "
                f"`ntuhr bag recover {path}` rebuilds it"
            )
        raise BagError(f"{path} is not a rosbag2 bag (no metadata.yaml)")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:
        raise BagError(f"{path} cannot be read: {exc}") from None
    return reader


def _connection_qos(conn) -> TopicQos:
    profiles = getattr(conn.ext, "offered_qos_profiles", None) or []
    if profiles and isinstance(profiles[0], Qos):
        return TopicQos.from_rosbags(profiles[0])
    return default_qos(conn.topic)


def read_messages(path: Path | str, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Every message of the bag in time order (optionally only ``topics``)."""
    reader = _open_reader(path)
    try:
        wanted = set(topics) if topics is not None else None
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if not conns:
            return  # rosbags reads every connection when given none
        qos = {c.id: _connection_qos(c) for c in conns}
        messages = reader.messages(connections=conns)
        while True:
            try:
                conn, t_ns, raw = next(messages)
            except StopIteration:
                return
            except Exception as exc:  # a corrupt chunk, a file cut short under an index
                raise BagError(f"{path} cannot be read further: {exc}") from None
            yield BagMessage(conn.topic, conn.msgtype, int(t_ns), bytes(raw), qos[conn.id])
    finally:
        reader.close()


def bag_topics(path: Path | str) -> dict[str, tuple[str, TopicQos]]:
    """topic -> (msgtype, offered QoS)."""
    reader = _open_reader(path)
    try:
        return {c.topic: (c.msgtype, _connection_qos(c)) for c in reader.connections}
    finally:
        reader.close()


def bag_info(path: Path | str) -> dict:
    """A JSON-ready summary: storage, version, duration, start/end, per-topic counts and QoS."""
    reader = _open_reader(path)
    try:
        import yaml

        meta = yaml.safe_load((Path(path) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        topics = {}
        for c in reader.connections:
            q = _connection_qos(c)
            entry = topics.setdefault(
                c.topic,
                {
                    "type": c.msgtype,
                    "count": 0,
                    "reliability": "reliable" if q.reliable else "best_effort",
                    "durability": "transient_local" if q.transient_local else "volatile",
                },
            )
            entry["count"] += c.msgcount
        return {
            "path": str(Path(path)),
            "version": int(meta["version"]),
            "storage": meta["storage_identifier"],
            "message_count": int(reader.message_count),
            "start_ns": int(reader.start_time) if reader.message_count else None,
            "end_ns": int(reader.end_time) if reader.message_count else None,
            "duration_s": (reader.duration / 1e9) if reader.message_count else 0.0,
            "topics": topics,
        }
    finally:
        reader.close()
