"""rosbag2 bags written and read with ``rosbags`` (no rclpy here).

Bags are rosbag2 with metadata version 9 (what Jazzy's ``ros2 bag`` reads), MCAP by default
and sqlite3 on request. Messages are stored as the CDR bytes rclpy gives
(``serialize_message`` or a ``raw=True`` subscription), with the Jazzy type store's message
definitions and type hashes, and with the QoS profile each topic was offered with, so that a
real ``ros2 bag play`` latches ``/map`` (transient_local) just as our player does.
"""

from __future__ import annotations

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
LATCHED_TOPICS = frozenset({"/map", "/plan", "/footsteps", "/robot_description", "/tf_static"})

_SENSOR = TopicQos(reliable=True, transient_local=False, depth=5)
_DEFAULT = TopicQos(reliable=True, transient_local=False, depth=10)
_LATCHED = TopicQos(reliable=True, transient_local=True, depth=1)
_STREAM = TopicQos(reliable=True, transient_local=False, depth=100)

#: The interface contract (README, "Interface contract"): topic -> (type, the QoS its
#: publishers offer: QOS_SENSOR, QOS_DEFAULT or QOS_LATCHED of ``ntuhr_bringup.ros``).
#: The recorder subscribes these before any publisher appears.
CONTRACT_TOPICS: dict[str, tuple[str, TopicQos]] = {
    "/clock": ("rosgraph_msgs/msg/Clock", _DEFAULT),
    "/joint_states": ("sensor_msgs/msg/JointState", _STREAM),
    "/imu": ("sensor_msgs/msg/Imu", _STREAM),
    "/l_sole/wrench": ("geometry_msgs/msg/WrenchStamped", _STREAM),
    "/r_sole/wrench": ("geometry_msgs/msg/WrenchStamped", _STREAM),
    "/ground_truth/odom": ("nav_msgs/msg/Odometry", _DEFAULT),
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

    def __init__(self, path: Path | str, storage: str = "mcap") -> None:
        if storage not in STORAGES:
            raise BagError(f"unknown bag storage {storage!r} (use one of {', '.join(STORAGES)})")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already: choose a new output folder")
        self._writer = Writer(self.path, version=METADATA_VERSION, storage_plugin=STORAGES[storage])
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.count = 0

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
        if topic not in self._connections:
            self.add_topic(topic, msgtype, qos)
        self._writer.write(self._connections[topic], int(t_ns), data)
        self.count += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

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
        for conn, t_ns, raw in reader.messages(connections=conns):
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
