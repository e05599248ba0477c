"""``ntuhr plot BAG``: draw a bag (map with plan and footsteps, disparity and depth, faces), or
``--scene``: the robot in its map from /tf."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ntuhr_bringup import argtypes


def register(sub: argparse._SubParsersAction) -> None:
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
