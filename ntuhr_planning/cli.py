"""``ntuhr plan``: plan a path and its footsteps on a map file, or run Moving AI scenarios.

Examples::

    ntuhr plan --map willow-full-0.05.yaml --start 10,12,0 --goal 40,30,1.57 --json
    ntuhr plan --map den520d.map --resolution 0.25 --start 20,10,0 --goal 40,50,0 --plot /tmp/p.png
    ntuhr plan --map den520d.map --resolution 0.25 --scen den520d.map.scen --max-scenarios 50

Exit codes: 0 a plan was found (every scenario solved), 1 none was, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ntuhr_bringup import argtypes
from ntuhr_bringup.cli import CliError
from ntuhr_common.types import Pose2D


def _pose(text: str) -> Pose2D:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,YAW (three numbers)") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,YAW (three numbers)")
    if not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r} has a non-finite value")
    return Pose2D(*vals)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "plan",
        help="plan a path and footsteps on a map (NF1-guided RRT)",
        description="Plan a footstep path with the RRT of the NTUHR report (DISTANCE = NF1 or L2).",
    )
    p.add_argument("--map", required=True, type=Path, help="ROS map .yaml or Moving AI .map")
    p.add_argument("--start", type=_pose, help="start X,Y,YAW [m, m, rad] in the map frame")
    p.add_argument("--goal", type=_pose, help="goal X,Y,YAW [m, m, rad]")
    p.add_argument("--scen", type=Path, help="Moving AI .scen file: run its scenarios instead of one query")
    p.add_argument("--metric", choices=("nf", "l2"), default="nf", help="RRT DISTANCE (default nf)")
    p.add_argument("--seed", type=argtypes.seed, default=0, help="random seed (default 0)")
    p.add_argument("--time-limit", type=float, default=5.0, help="planning time limit per query [s] (default 5)")
    p.add_argument("--resolution", type=argtypes.finite_float, default=None, help="Moving AI cell size [m/cell] (default 0.05)")
    p.add_argument("--footprint-radius", type=argtypes.finite_float, default=0.12, help="robot footprint radius [m] (default 0.12)")
    p.add_argument("--unknown-free", action="store_true", help="treat unknown map cells as free")
    p.add_argument("--random-control-prob", type=argtypes.finite_float, default=0.0,
                   help="probability of a random-control extension (completeness option, default 0)")
    p.add_argument("--controls", choices=("report", "robot"), default=None,
                   help="control set U: 'report' (the report's three arcs) or 'robot' (those and turning in "
                        "place by +-pi/6, as the planner node; the default)")
    p.add_argument("--turn-in-place", action="store_true",
                   help="add turning in place by +-pi/6 to the report's U (the same as --controls robot)")
    p.add_argument("--footsteps", choices=("adapted", "report"), default="adapted",
                   help="footstep generator: 'adapted' (equal pieces per segment, the default) or 'report' "
                        "(the report's reference / compared point scan, docs/report.md)")
    p.add_argument("--goal-bias", type=argtypes.finite_float, default=None, help="probability of targeting the goal (default 0.9 for nf, 0.1 for l2)")
    p.add_argument("--max-scenarios", type=argtypes.non_negative_int, default=20,
                   help="--scen: number of scenarios, evenly spread over the file (default 20; 0 = all)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--plot", type=Path, help="write a PNG of the map, tree, path and footsteps")
    p.set_defaults(func=run)


def _build(args: argparse.Namespace):
    from ntuhr_common.errors import MapError
    from ntuhr_common.maps import load_map
    from ntuhr_description.feet import FootstepLimits
    from ntuhr_planning.controls import control_set
    from ntuhr_planning.planner import FootstepPlanner, PlannerConfig
    from ntuhr_planning.rrt import RRTConfig

    if not math.isfinite(args.time_limit) or args.time_limit <= 0:
        raise CliError(f"--time-limit {args.time_limit} must be a positive number of seconds")
    try:
        omap = load_map(args.map, resolution=args.resolution)
    except MapError as exc:
        raise CliError(str(exc)) from None
    rrt_kw: dict[str, Any] = {"metric": args.metric, "random_control_probability": args.random_control_prob}
    if args.goal_bias is not None:
        rrt_kw["goal_bias"] = args.goal_bias
    if args.turn_in_place and args.controls == "report":
        raise CliError("--turn-in-place adds turning in place to U: it contradicts --controls report")
    rrt_kw["controls"] = control_set("robot" if args.turn_in_place else (args.controls or "robot"))
    try:
        limits = FootstepLimits.report() if args.footsteps == "report" else FootstepLimits()
        config = PlannerConfig(
            footprint_radius_m=args.footprint_radius, unknown_is_free=args.unknown_free, rrt=RRTConfig(**rrt_kw),
            footsteps=limits,
        )
        planner = FootstepPlanner(omap, config)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    t0 = time.perf_counter()
    if args.metric == "nf":
        planner.rrt.graph  # noqa: B018 - the map's NF1 graph: preprocessing, like the C-space
    args.preprocessing_s = time.perf_counter() - t0
    return planner


def run(args: argparse.Namespace) -> int:
    if args.scen is not None:
        return run_scenarios(args)
    if args.start is None or args.goal is None:
        raise CliError("--start and --goal are required (or --scen FILE)")
    from ntuhr_planning.errors import FootstepError, NoPathFound, PlanningError

    planner = _build(args)
    rng = np.random.default_rng(args.seed)
    out: dict[str, Any] = {
        "success": False,
        "planning_time_s": None,
        "metric": args.metric,
        "tree_size": 0,
        "path_length_m": None,
        "path": [],
        "footsteps": [],
        "error": None,
        "map_preprocessing_s": round(args.preprocessing_s, 6),
    }
    tree = path = steps = None
    code = 0
    try:
        plan = planner.plan(args.start, args.goal, rng=rng, time_limit_s=args.time_limit)
    except FootstepError as exc:
        out["error"] = str(exc)
        code = 1
    except NoPathFound as exc:  # includes PlanningTimeout
        out["error"] = str(exc)
        out["tree_size"] = int(exc.stats.get("tree_size", 0))
        tree = exc.stats.get("tree")
        code = 1
    except PlanningError as exc:  # start/goal outside the map or occupied: bad input
        out["error"] = str(exc)
        code = 2
    else:
        r = plan.result
        tree, path, steps = r.tree, r.path, plan.footsteps
        out.update(
            success=True,
            planning_time_s=round(r.planning_time_s, 6),
            tree_size=r.tree_size,
            path_length_m=round(r.path_length_m, 4),
            path=[[round(float(v), 5) for v in p] for p in r.path],
            # full precision: the report generator's steps turn exactly theta_max1, the walking
            # controller's limit too, and a yaw rounded to 5 decimals crossed it
            footsteps=[s.to_dict() for s in steps],
        )
    if args.plot is not None:
        from ntuhr_planning.plot import plot_plan

        status = "ok" if out["success"] else "failed"
        plot_plan(
            args.plot, planner.cspace, start=args.start, goal=args.goal, tree=tree, path=path, footsteps=steps,
            limits=planner.config.footsteps,
            title=f"{args.map.name}  metric={args.metric}  seed={args.seed}  {status}  tree={out['tree_size']}",
        )
    if args.json:
        print(json.dumps(out))
    elif out["success"]:
        print(
            f"plan found in {out['planning_time_s']:.3f} s: {out['path_length_m']:.2f} m, "
            f"{len(out['footsteps'])} footsteps, tree of {out['tree_size']} nodes ({args.metric})"
        )
    else:
        print(f"ntuhr plan: {out['error']}", file=sys.stderr)
    if code == 2 and not args.json:
        return 2
    return code


def run_scenarios(args: argparse.Namespace) -> int:
    from ntuhr_common.errors import MapError
    from ntuhr_common.maps import load_scenarios
    from ntuhr_planning.errors import PlanningError
    from ntuhr_planning.planner import heading_along_nf

    planner = _build(args)
    try:
        scenarios = load_scenarios(args.scen)
    except MapError as exc:
        raise CliError(str(exc)) from None
    om = planner.omap
    if scenarios and (scenarios[0].width, scenarios[0].height) != (om.width, om.height):
        raise CliError(
            f"{args.scen.name} is for a {scenarios[0].width}x{scenarios[0].height} map, {args.map.name} is {om.width}x{om.height}"
        )
    if args.max_scenarios < 0:
        raise CliError(f"--max-scenarios {args.max_scenarios} must be >= 0")
    if args.max_scenarios and len(scenarios) > args.max_scenarios:
        idx = np.linspace(0, len(scenarios) - 1, args.max_scenarios).round().astype(int)
        scenarios = [scenarios[i] for i in idx]
    rows: list[dict[str, Any]] = []
    for i, sc in enumerate(scenarios):
        (sx, sy), (gx, gy) = sc.start_world(om), sc.goal_world(om)
        yaw = heading_along_nf(planner, (sx, sy), (gx, gy))  # the scenarios have no heading
        row: dict[str, Any] = {
            "bucket": sc.bucket, "start": [sx, sy], "goal": [gx, gy],
            "optimal_length_m": round(sc.optimal_length * om.resolution, 4),
        }
        try:
            plan = planner.plan(Pose2D(sx, sy, yaw), Pose2D(gx, gy, yaw), rng=np.random.default_rng(args.seed + i),
                                time_limit_s=args.time_limit)
        except PlanningError as exc:
            row.update(success=False, error=str(exc), infeasible=isinstance(exc, ValueError))
        else:
            r = plan.result
            row.update(success=True, planning_time_s=round(r.planning_time_s, 5), tree_size=r.tree_size,
                       path_length_m=round(r.path_length_m, 4),
                       length_ratio=round(r.path_length_m / max(row["optimal_length_m"], 1e-9), 4), error=None)
        rows.append(row)
    feasible = [r for r in rows if not r.get("infeasible")]
    solved = [r for r in feasible if r["success"]]
    summary = {
        "scenarios": len(rows),
        "infeasible_for_footprint": len(rows) - len(feasible),
        "solved": len(solved),
        "success_rate": round(len(solved) / len(feasible), 4) if feasible else None,
        "median_time_s": float(np.median([r["planning_time_s"] for r in solved])) if solved else None,
        "max_time_s": float(np.max([r["planning_time_s"] for r in solved])) if solved else None,
        "median_length_ratio": float(np.median([r["length_ratio"] for r in solved])) if solved else None,
    }
    if args.json:
        print(json.dumps({"map": str(args.map), "metric": args.metric, "summary": summary, "results": rows}))
    else:
        for r in rows:
            status = (f"ok {r['planning_time_s']:.3f} s, {r['path_length_m']:.2f} m ({r['length_ratio']:.2f}x optimal)"
                      if r["success"] else f"FAILED: {r['error']}")
            print(f"bucket {r['bucket']:3d}: {status}")
        print(json.dumps(summary))
    return 0 if feasible and len(solved) == len(feasible) else 1
