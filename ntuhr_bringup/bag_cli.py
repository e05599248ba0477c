"""``ntuhr bag record | play | info | recover``: rosbag2 bags without the ros2 CLI.

Exit codes: 0 done; 1 the job failed midway (a full disk while recording, a corrupt chunk met
while playing); 2 bad input (one line; a bag that cannot be opened counts as input).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from pathlib import Path

from ntuhr_bringup import argtypes


def register(sub: argparse._SubParsersAction) -> None:
    bag = sub.add_parser("bag", help="record, play and inspect rosbag2 bags (MCAP or sqlite3)")
    bsub = bag.add_subparsers(dest="bag_command", metavar="ACTION")

    rec = bsub.add_parser("record", help="record topics into a new bag")
    rec.add_argument("-o", "--output", required=True, type=Path, help="new bag folder")
    rec.add_argument("topics", nargs="*", help="topics to record")
    rec.add_argument("--all", action="store_true", help="record every topic (except /rosout, /parameter_events)")
    rec.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    rec.add_argument("--duration", type=argtypes.positive_float, default=None, help="stop after S seconds")
    rec.add_argument("--max-messages", type=argtypes.positive_int, default=None, help="stop after N messages")
    rec.set_defaults(func=_record)

    play = bsub.add_parser("play", help="publish a bag's messages at their recorded pace")
    play.add_argument("bag", type=Path)
    play.add_argument("--rate", type=argtypes.positive_float, default=1.0, help="playback speed factor")
    play.add_argument("--loop", action="store_true", help="play again and again until interrupted")
    play.add_argument("--clock", action="store_true", help="publish /clock with the bag's time")
    play.add_argument("--topics", nargs="+", default=None, help="play only these topics")
    play.add_argument(
        "--wait-for-subscribers",
        type=argtypes.non_negative_float,
        default=0.0,
        metavar="S",
        help="wait up to S seconds until every played topic has a subscriber",
    )
    play.set_defaults(func=_play)

    info = bsub.add_parser("info", help="summarise a bag")
    info.add_argument("bag", type=Path)
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=_info)

    recover = bsub.add_parser(
        "recover",
        help="rebuild metadata.yaml and the index of a bag whose recording was cut short",
        description="Rebuild a bag from what its recorder flushed before it was killed "
        "(MCAP chunks, sqlite3 commits, about every second). The old file is kept as <file>.orig.",
    )
    recover.add_argument("bag", type=Path)
    recover.add_argument("--no-keep", action="store_true", help="delete the old storage file")
    recover.add_argument("--json", action="store_true")
    recover.set_defaults(func=_recover)

    bag.set_defaults(func=lambda args: (bag.print_help(), 2)[1])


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

    from ntuhr_bringup.bag_ros import Recorder
    from ntuhr_bringup.runtime import cli_session

    stop = threading.Event()
    with cli_session(stop) as ex:
        try:
            rec = Recorder(args.output, args.topics or None, storage=args.storage)
        except BagError as exc:
            raise CliError(str(exc)) from None
        ex.add_node(rec)
        t_end = time.monotonic() + args.duration if args.duration else None
        try:
            while not stop.is_set() and not rec.failure:
                ex.spin_once(timeout_sec=0.05)
                if t_end is not None and time.monotonic() >= t_end:
                    break
                if args.max_messages is not None and rec.total >= args.max_messages:
                    break
        finally:
            rec.close()
            counts, lost, failure = dict(rec.counts), rec.lost, rec.failure
            not_kept = {t: rec.dropped.get(t, 0) + rec.unwritten.get(t, 0) for t in set(rec.dropped) | set(rec.unwritten)}
    summary = ", ".join(f"{t}: {n}" for t, n in sorted(counts.items())) or "nothing"
    print(f"recorded {sum(counts.values())} messages into {args.output} ({summary})", file=sys.stderr)
    if lost:
        detail = ", ".join(f"{t}: {n}" for t, n in sorted(not_kept.items()) if n)
        print(f"could not keep {lost} messages ({detail})", file=sys.stderr)
    if failure:
        from ntuhr_bringup.cli import JobFailed

        raise JobFailed(failure)
    return 0


def _play(args: argparse.Namespace) -> int:
    from ntuhr_bringup.bags import BagError
    from ntuhr_bringup.cli import CliError

    if not (args.rate > 0):
        raise CliError(f"--rate {args.rate} must be positive")
    from ntuhr_bringup.bag_ros import Player
    from ntuhr_bringup.bags import bag_topics
    from ntuhr_bringup.runtime import cli_session, spin_until

    try:
        present = bag_topics(args.bag)
    except BagError as exc:
        raise CliError(str(exc)) from None
    absent = [t for t in args.topics or [] if t not in present]
    if absent:
        raise CliError(f"--topics: {', '.join(absent)} not in {args.bag} (it has {', '.join(sorted(present)) or 'no topic'})")
    stop = threading.Event()
    with cli_session(stop) as ex:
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
        ex.add_node(player)
        spinner = threading.Thread(target=spin_until, args=(ex, stop), daemon=True)
        spinner.start()
        watcher = threading.Thread(target=lambda: (stop.wait(), player.stop()), daemon=True)
        watcher.start()
        try:
            n = player.play()
        except BagError as exc:
            from ntuhr_bringup.cli import JobFailed

            raise JobFailed(f"{exc} (after {player.published} messages)") from None
        finally:
            stop.set()
            spinner.join(timeout=2)
            errors = sorted(abs(e) for e in player.timing_errors_s)
    median_ms = errors[len(errors) // 2] * 1e3 if errors else 0.0
    print(f"played {n} messages from {args.bag} (median timing error {median_ms:.2f} ms)", file=sys.stderr)
    return 0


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


def _recover(args: argparse.Namespace) -> int:
    from ntuhr_bringup.bag_recover import recover_bag
    from ntuhr_bringup.bags import BagError
    from ntuhr_bringup.cli import CliError

    try:
        rec = recover_bag(args.bag, keep_original=not args.no_keep)
    except BagError as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps({"path": str(rec.path), "storage": rec.storage, "message_count": rec.total,
                          "topics": rec.counts, "skipped_topics": rec.skipped_topics, "stopped": rec.stopped}))
    else:
        summary = ", ".join(f"{t}: {n}" for t, n in sorted(rec.counts.items())) or "nothing"
        print(f"recovered {rec.total} messages into {rec.path} ({summary})")
        if rec.stopped:
            print(f"the file was read up to its last whole record ({rec.stopped})")
        for topic, why in sorted(rec.skipped_topics.items()):
            print(f"not recovered: {topic}: {why}")
    return 0
