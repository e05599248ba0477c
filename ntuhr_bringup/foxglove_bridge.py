"""Serve every ROS topic to the Foxglove app over a WebSocket on 127.0.0.1.

Each topic found on the graph becomes a Foxglove channel with schema encoding ``ros2msg``
(the message definition from the Jazzy type store) and message encoding ``cdr``; the bytes
of a ``raw=True`` subscription go through unchanged, so nothing is deserialised here.

Run by ``ntuhr bringup --foxglove`` (or ``python -m ntuhr_bringup.foxglove_bridge --port N``);
open Foxglove and connect to ``ws://127.0.0.1:8765``.
"""

from __future__ import annotations

import argparse
import sys

import foxglove  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from ntuhr_bringup.bag_ros import import_message_type  # noqa: E402
from ntuhr_bringup.bags import BagError, typestore  # noqa: E402
from ntuhr_bringup.runtime import Diagnostics, run_node


class FoxgloveBridge(Node):
    def __init__(self, port: int = 8765, host: str = "127.0.0.1", **kwargs) -> None:
        super().__init__("ntuhr_foxglove", **kwargs)
        self.diag = Diagnostics(self, "foxglove_bridge")
        self._server = foxglove.start_server(name="ntuhr", host=host, port=port)
        self._channels: dict[str, foxglove.Channel] = {}
        self._subs = {}
        self._skipped: set[str] = set()
        self.get_logger().info(f"serving topics for Foxglove on ws://{host}:{self._server.port}")
        self._discover()
        self.create_timer(1.0, self._discover)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._channels or topic in self._skipped or len(types) != 1:
                continue
            msgtype = types[0]
            try:
                cls = import_message_type(msgtype)
                msgdef, _ = typestore().generate_msgdef(msgtype, ros_version=2)
            except (BagError, KeyError) as exc:
                self._skipped.add(topic)
                self.get_logger().warn(f"not serving {topic}: {exc}")
                continue
            infos = self.get_publishers_info_by_topic(topic)
            latched = any(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            qos = QoSProfile(
                depth=5,
                reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
            )
            schema = foxglove.Schema(name=msgtype.replace("/msg/", "/"), encoding="ros2msg", data=msgdef.encode())
            channel = foxglove.Channel(topic, schema=schema, message_encoding="cdr")
            self._channels[topic] = channel
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, ch=channel: ch.log(data), qos, raw=True
            )
        self.diag.ok(f"serving {len(self._channels)} topics", skipped=len(self._skipped))

    def shutdown(self) -> None:
        self._server.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ntuhr-foxglove")
    parser.add_argument("--port", type=int, default=8765)
    args, ros_args = parser.parse_known_args(argv)
    return run_node(lambda: FoxgloveBridge(port=args.port), ["ntuhr_foxglove", *ros_args])


if __name__ == "__main__":
    sys.exit(main())
