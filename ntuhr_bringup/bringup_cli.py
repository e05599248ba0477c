"""``ntuhr bringup``: start the robot stack under the supervisor."""

from __future__ import annotations

import argparse
import sys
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


def _bringup(args: argparse.Namespace) -> int:
    from ntuhr_bringup.cli import CliError
    from ntuhr_bringup.config_schema import load_config, select_nodes
    from ntuhr_common.errors import ConfigError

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
