"""``ntuhr bag record | play | info``: rosbag2 bags without the ros2 CLI."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    bag = sub.add_parser("bag", help="record, play and inspect rosbag2 bags (MCAP or sqlite3)")
    bsub = bag.add_subparsers(dest="bag_command", metavar="ACTION")

    rec = bsub.add_parser("record", help="record topics into a new bag")
    rec.add_argument("-o", "--output", required=True, type=Path, help="new bag folder")
    rec.add_argument("topics", nargs="*", help="topics to record")
    rec.add_argument("--all", action="store_true", help="record every topic (except /rosout, /parameter_events)")
    rec.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    rec.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    rec.add_argument("--max-messages", type=int, default=None, help="stop after N messages")
    rec.set_defaults(func=_record)

    play = bsub.add_parser("play", help="publish a bag's messages at their recorded pace")
    play.add_argument("bag", type=Path)
    play.add_argument("--rate", type=float, default=1.0, help="playback speed factor")
    play.add_argument("--loop", action="store_true", help="play again and again until interrupted")
    play.add_argument("--clock", action="store_true", help="publish /clock with the bag's time")
    play.add_argument("--topics", nargs="+", default=None, help="play only these topics")
    play.add_argument(
        "--wait-for-subscribers",
        type=float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds until every played topic has a subscriber",
    )
    play.set_defaults(func=_play)

    info = bsub.add_parser("info", help="summarise a bag")
    info.add_argument("bag", type=Path)
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=_info)

    bag.set_defaults(func=lambda args: (bag.print_help(), 2)[1])


def _install_stop_handlers(stop: threading.Event) -> None:
    def handler(signum, frame):
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _record(args: argparse.Namespace) -> int:
    from ntuhr_bringup.bags import BagError
    from ntuhr_bringup.cli import CliError

    if not args.topics and not args.all:
        raise CliError("name the topics to record, or pass --all")
    if args.topics and args.all:
        raise CliError("give topics or --all, not both")
    if args.output.exists():
        raise CliError(f"{args.output} exists already: choose a new output folder")
    bad = [t for t in args.topics if not t.startswith("/")]
    if bad:
        raise CliError(f"topic {bad[0]!r} must be absolute (start with '/')")

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ntuhr_bringup.bag_ros import Recorder

    stop = threading.Event()
    _install_stop_handlers(stop)
    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    try:
        try:
            rec = Recorder(args.output, args.topics or None, storage=args.storage)
        except BagError as exc:
            raise CliError(str(exc)) from None
        ex = SingleThreadedExecutor()
        ex.add_node(rec)
        t_end = time.monotonic() + args.duration if args.duration else None
        try:
            while not stop.is_set():
                ex.spin_once(timeout_sec=0.05)
                if t_end is not None and time.monotonic() >= t_end:
                    break
                if args.max_messages is not None and rec.total >= args.max_messages:
                    break
        finally:
            rec.close()
            counts = dict(rec.counts)
            ex.shutdown()
            rec.destroy_node()
    finally:
        rclpy.try_shutdown()
    summary = ", ".join(f"{t}: {n}" for t, n in sorted(counts.items())) or "nothing"
    print(f"recorded {sum(counts.values())} messages into {args.output} ({summary})", file=sys.stderr)
    return 0


def _play(args: argparse.Namespace) -> int:
    from ntuhr_bringup.bags import BagError
    from ntuhr_bringup.cli import CliError

    if not (args.rate > 0):
        raise CliError(f"--rate {args.rate} must be positive")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ntuhr_bringup.bag_ros import Player

    stop = threading.Event()
    _install_stop_handlers(stop)
    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    try:
        try:
            player = Player(
                args.bag,
                rate=args.rate,
                loop=args.loop,
                clock=args.clock,
                topics=args.topics,
                wait_for_subscribers_s=args.wait_for_subscribers,
            )
        except BagError as exc:
            raise CliError(str(exc)) from None
        ex = SingleThreadedExecutor()
        ex.add_node(player)
        spinner = threading.Thread(target=lambda: _spin_until(ex, stop), daemon=True)
        spinner.start()
        watcher = threading.Thread(target=lambda: (stop.wait(), player.stop()), daemon=True)
        watcher.start()
        try:
            n = player.play()
        finally:
            stop.set()
            spinner.join(timeout=2)
            ex.shutdown()
            errors = sorted(abs(e) for e in player.timing_errors_s)
            player.destroy_node()
    finally:
        rclpy.try_shutdown()
    median_ms = errors[len(errors) // 2] * 1e3 if errors else 0.0
    print(f"played {n} messages from {args.bag} (median timing error {median_ms:.2f} ms)", file=sys.stderr)
    return 0


def _spin_until(ex, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            ex.spin_once(timeout_sec=0.05)
        except Exception:
            return


def _info(args: argparse.Namespace) -> int:
    from ntuhr_bringup.bags import BagError, bag_info
    from ntuhr_bringup.cli import CliError

    try:
        info = bag_info(args.bag)
    except BagError as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"Files:     {info['path']}")
    print(f"Storage:   {info['storage']} (rosbag2 metadata version {info['version']})")
    print(f"Duration:  {info['duration_s']:.3f} s")
    print(f"Messages:  {info['message_count']}")
    print("Topics:")
    for topic, t in sorted(info["topics"].items()):
        print(f"  {topic:<32} {t['type']:<36} {t['count']:>8}  {t['reliability']}, {t['durability']}")
    return 0
