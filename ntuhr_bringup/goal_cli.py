"""``ntuhr goal X Y [YAW]``: send a goal pose on ``/goal_pose`` once its readers are there."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable, Sequence

from ntuhr_bringup import argtypes


def register(sub: argparse._SubParsersAction) -> None:
    g = sub.add_parser("goal", help="send a goal pose on /goal_pose (map frame)")
    g.add_argument("x", type=argtypes.finite_float, help="[m]")
    g.add_argument("y", type=argtypes.finite_float, help="[m]")
    g.add_argument("yaw", type=argtypes.finite_float, nargs="?", default=0.0, help="[rad]")
    g.add_argument("--frame", default="map")
    g.add_argument("--timeout", type=argtypes.positive_float, default=10.0, help="wait this long for the subscribers [s]")
    g.add_argument(
        "--wait-for",
        nargs="+",
        default=["ntuhr_planner"],
        metavar="NODE",
        help="nodes that must all have matched before the goal is sent, e.g. ntuhr_planner ntuhr_bag_recorder "
        "('' = any subscriber)",
    )
    g.set_defaults(func=_goal)


def missing_subscribers(wanted: Sequence[str], subscribers: Iterable[tuple[str, str]]) -> list[str]:
    """The names of ``wanted`` that are none of ``subscribers`` ((node name, namespace) pairs).

    A wanted name is a plain node name (``ntuhr_planner``) or a fully qualified one
    (``/robot/ntuhr_planner``); the order of ``wanted`` is kept.
    """
    known: set[str] = set()
    for name, namespace in subscribers:
        known.add(name)
        known.add(f"{namespace.rstrip('/')}/{name}")
    return [w for w in wanted if w not in known]


def _goal(args: argparse.Namespace) -> int:
    from ntuhr_bringup.cli import CliError

    if not all(math.isfinite(v) for v in (args.x, args.y, args.yaw)):
        raise CliError("goal coordinates must be finite numbers")
    if isinstance(args.wait_for, str):  # a caller building the namespace by hand
        args.wait_for = [args.wait_for]
    wanted = list(dict.fromkeys(n for n in (args.wait_for or []) if n))  # '' = any subscriber
    import time

    import rclpy
    from geometry_msgs.msg import PoseStamped

    from ntuhr_bringup.conversions import pose2d_to_pose
    from ntuhr_bringup.runtime import QOS_DEFAULT
    from ntuhr_common.types import Pose2D

    rclpy.init(args=[])
    try:
        node = rclpy.create_node("ntuhr_goal")
        pub = node.create_publisher(PoseStamped, "/goal_pose", QOS_DEFAULT)
        # Matched with every subscriber the graph knows, the planner among them (a recorder
        # may match first: discovery takes 5 ms or 1-2 s, one subscriber at a time).
        deadline = time.monotonic() + args.timeout

        def not_ready() -> str:
            """'' once every wanted node subscribes and the publisher matched them all, else why not.

            A running bringup's supervisor is waited for too when it is on the graph: it keeps
            the goal to send it again to a planner or sim it restarts."""
            infos = node.get_subscriptions_info_by_topic("/goal_pose")
            names = {n for n, _ns in node.get_node_names_and_namespaces()}
            also = ["ntuhr_bringup"] if "ntuhr_bringup" in names and "ntuhr_bringup" not in wanted else []
            missing = missing_subscribers(wanted + also, ((i.node_name, i.node_namespace) for i in infos))
            if missing:
                return f"{', '.join(missing)} {'does' if len(missing) == 1 else 'do'} not subscribe /goal_pose"
            if not infos:
                return "nobody subscribes /goal_pose"
            matched = pub.get_subscription_count()
            if matched < len(infos):
                return f"matched {matched} of the {len(infos)} subscribers of /goal_pose"
            return ""

        while reason := not_ready():
            if time.monotonic() > deadline:
                print(f"ntuhr goal: error: {reason} after {args.timeout:g} s", file=sys.stderr)
                return 1
            time.sleep(0.05)
        msg = PoseStamped()
        msg.header.frame_id = args.frame
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.pose = pose2d_to_pose(Pose2D(args.x, args.y, args.yaw))
        pub.publish(msg)
        acked = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=max(3.0, min(args.timeout, 10.0))))
        node.destroy_node()
        if not acked:
            print("ntuhr goal: error: the goal was sent but not every subscriber acknowledged it", file=sys.stderr)
            return 1
        print(f"goal ({args.x:g}, {args.y:g}, {args.yaw:g}) sent in frame {args.frame}")
    finally:
        rclpy.try_shutdown()
    return 0
