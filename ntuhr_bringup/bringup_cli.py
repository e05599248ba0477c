"""``ntuhr bringup``, ``ntuhr goal`` and ``ntuhr plot``."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

from ntuhr_bringup import argtypes


def register(sub: argparse._SubParsersAction) -> None:
    b = sub.add_parser("bringup", help="start the robot stack (default: against the simulated NTUHR-II)")
    b.add_argument("--config", default=None,
                   help="YAML overriding config/default.yaml, or a shipped name ('report': the report's methods)")
    b.add_argument("--only", nargs="+", metavar="NODE", default=None, help="start only these nodes")
    b.add_argument("--duration", type=argtypes.positive_float, default=None, metavar="S", help="stop after S seconds")
    b.add_argument("--record", type=Path, default=None, metavar="BAG", help="record every topic into BAG")
    b.add_argument("--foxglove", action="store_true", help="serve every topic on 127.0.0.1 for the Foxglove app")
    b.add_argument("--foxglove-port", type=argtypes.port, default=8765)
    b.add_argument("--list", action="store_true", help="list the configured nodes and exit")
    b.set_defaults(func=_bringup)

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

    p = sub.add_parser("plot", help="draw a bag: map with plan and footsteps, disparity and depth, face tracks")
    p.add_argument("bag", type=Path)
    p.add_argument("-o", "--out", type=Path, default=None, help="output folder (default: <bag>_plots)")
    p.add_argument("--depth-at", type=argtypes.non_negative_float, default=None, metavar="S",
                   help="draw the depth frame of S seconds into the bag (default: the newest)")
    p.add_argument("--scene", action="store_true",
                   help="draw the robot in its map with the footsteps and the point cloud, from /tf, /tf_static and "
                   "/robot_description, into one PNG (-o: its path; default <bag>_plots/scene.png)")
    p.add_argument("--scene-at", type=argtypes.non_negative_float, default=None, metavar="S",
                   help="with --scene: the scene of the last /points up to S seconds into the bag")
    p.set_defaults(func=_plot)


def _bringup(args: argparse.Namespace) -> int:
    from ntuhr_bringup.cli import CliError
    from ntuhr_bringup.config_schema import ConfigError, load_config, select_nodes

    try:
        config = load_config(args.config)
        nodes = select_nodes(config, args.only)
    except ConfigError as exc:
        raise CliError(str(exc)) from None
    if args.duration is not None and not (args.duration > 0):
        raise CliError(f"--duration {args.duration} must be positive")
    if args.record is not None and args.record.exists():
        raise CliError(f"--record {args.record}: exists already, choose a new folder")
    if args.list:
        for spec in config.nodes.values():
            flag = "" if spec.installed() else "  (not installed)"
            print(f"{spec.name:<10} {spec.module:<32} {'on ' if spec.enabled else 'off'} {spec.description}{flag}")
        return 0
    missing = [s for s in nodes if not s.installed()]
    for s in missing:
        print(f"[bringup] skipping {s.name}: module {s.module} is not installed", flush=True)
    nodes = [s for s in nodes if s.installed()]
    if not nodes:
        raise CliError("no node to start")
    extra: dict[str, list[str]] = {}
    if args.record is not None:
        extra["recorder"] = [sys.executable, "-m", "ntuhr_bringup.cli", "bag", "record", "--all", "-o", str(args.record)]
    if args.foxglove:
        extra["foxglove"] = [sys.executable, "-m", "ntuhr_bringup.foxglove_bridge", "--port", str(args.foxglove_port)]

    from ntuhr_bringup.bringup import Supervisor

    sup = Supervisor(config, nodes, extra_processes=extra)
    return sup.run(args.duration)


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

    from ntuhr_bringup.datatypes import Pose2D
    from ntuhr_bringup.ros import QOS_DEFAULT, pose2d_to_pose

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


def _plot_scene(args: argparse.Namespace) -> int:
    from ntuhr_bringup.bags import BagError
    from ntuhr_bringup.cli import CliError
    from ntuhr_bringup.plot_scene import plot_scene

    out = args.out or args.bag.with_name(args.bag.name + "_plots") / "scene.png"
    try:
        if args.scene_at is not None and not (args.scene_at >= 0):
            raise CliError(f"--scene-at {args.scene_at}: give seconds >= 0 since the bag's start")
        plot_scene(args.bag, out, args.scene_at)
    except BagError as exc:
        raise CliError(str(exc)) from None
    except ValueError as exc:
        print(f"ntuhr plot: {exc}", file=sys.stderr)
        return 1
    print(out)
    return 0


def _plot(args: argparse.Namespace) -> int:
    from ntuhr_bringup.bags import BagError
    from ntuhr_bringup.cli import CliError
    from ntuhr_bringup.plot import plot_bag

    if args.scene:
        return _plot_scene(args)
    out = args.out or args.bag.with_name(args.bag.name + "_plots")
    try:
        if args.depth_at is not None and not (args.depth_at >= 0):
            raise CliError(f"--depth-at {args.depth_at}: give seconds >= 0 since the bag's start")
        written = plot_bag(args.bag, out, args.depth_at)
    except BagError as exc:
        raise CliError(str(exc)) from None
    if not written:
        print(f"ntuhr plot: {args.bag} has none of /map, /depth, /disparity, /faces: nothing to draw", file=sys.stderr)
        return 1
    for path in written:
        print(path)
    return 0
