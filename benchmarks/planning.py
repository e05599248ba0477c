"""Figure 5 of the NTUHR report, reproduced: NF-RRT against L2-RRT in a bug trap, plus the
shared real maps, with OMPL's RRT, RRTConnect (SE2) and oc.RRT (the same discrete controls)
on the same problems, collision model and time limits, in the same run.

    python benchmarks/planning.py                 # 500 bug-trap runs per planner (long)
    python benchmarks/planning.py --runs 50 --scenarios 10     # a quick run

Planning time of our RRT includes computing NF1 for the goal; the map's C-space and NF1
graph are built once per map (reported as preprocessing), for every planner alike. Failed
runs count at the time they stopped (their time limit) in the time statistics.
JSON on stdout, progress on stderr, plots under --out (default /tmp/ntuhr-bench/planning).
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit, out_dir, progress, summary  # noqa: E402

from ntuhr_bringup.datapath import data_dir  # noqa: E402
from ntuhr_common.maps import load_map, load_scenarios  # noqa: E402
from ntuhr_common.types import Pose2D  # noqa: E402
from ntuhr_planning.errors import PlanningError  # noqa: E402
from ntuhr_planning.footsteps import generate_footsteps  # noqa: E402
from ntuhr_planning.planner import FootstepPlanner, PlannerConfig, heading_along_nf  # noqa: E402
from ntuhr_planning.rrt import DEFAULT_CONTROLS, WITH_TURN_IN_PLACE, RRTConfig  # noqa: E402
from ntuhr_planning.synthetic import bug_trap  # noqa: E402

# Moving AI maps have no scale. Their narrowest passages are one cell wide, so the cell must
# be wider than the robot (0.24 m) for the scenarios to be feasible at all; the maze's
# corridors are 32 cells wide, so it keeps the default 0.05 m.
MAPS: dict[str, tuple[str, float | None, str | None]] = {
    "willow": ("maps/ros/willow_full/willow-full-0.05.yaml", None, None),
    "depot": ("maps/ros/nav2_depot/depot.yaml", None, None),
    "den312d": ("maps/movingai/dao/den312d.map", 0.25, "maps/movingai/dao/den312d.map.scen"),
    "den520d": ("maps/movingai/dao/den520d.map", 0.25, "maps/movingai/dao/den520d.map.scen"),
    "32room_000": ("maps/movingai/room/32room_000.map", 0.4, "maps/movingai/room/32room_000.map.scen"),
    "maze512-32-0": ("maps/movingai/maze/maze512-32-0.map", 0.05, "maps/movingai/maze/maze512-32-0.map.scen"),
}
OMPL_PLANNERS = ("RRT", "RRTConnect", "cRRT")
#: Figure 5's main row: the same goal bias for both metrics (docs/report.md)
EQUAL_BIASES = (0.1, 0.5, 0.9)


def run_ours(planner: FootstepPlanner, start: Pose2D, goal: Pose2D, seed: int, limit: float) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    try:
        r = planner.rrt.plan(start, goal, rng=rng, time_limit_s=limit)
    except PlanningError as exc:
        return {"success": False, "time_s": time.perf_counter() - t0, "tree_size": int(exc.stats.get("tree_size", 0)),
                "error": type(exc).__name__}
    t1 = time.perf_counter()
    footsteps_ok = True
    try:
        generate_footsteps(r.path, planner.config.footsteps, planner.cspace)
    except PlanningError:
        footsteps_ok = False
    return {"success": True, "time_s": r.planning_time_s, "tree_size": r.tree_size, "path_length_m": r.path_length_m,
            "nf_time_s": r.nf_time_s, "footsteps_s": time.perf_counter() - t1, "footsteps_ok": footsteps_ok}


def run_ompl(planner: FootstepPlanner, start: Pose2D, goal: Pose2D, name: str, limit: float,
             controls, fresh_checker: bool = False) -> dict[str, Any]:
    """One OMPL run with the same set-up as ours: map-level things (the C-space and its point
    checker, whose cache of obstacle squares our RRTPlanner keeps warm across runs) outside
    the clock, per-query things (space, SimpleSetup, planner; for ours the NF1 wave and the
    tree) inside. Before, OMPL got a fresh checker per run and filled its cache on the clock."""
    from ntuhr_planning.ompl_reference import plan_ompl

    r = plan_ompl(planner.cspace, start, goal, name, time_limit_s=limit,
                  goal_tolerance_m=planner.config.rrt.goal_tolerance_m, controls=controls,
                  checker=None if fresh_checker else planner.rrt._exact)
    out = {"success": r.success, "time_s": r.planning_time_s, "tree_size": r.tree_size}
    if r.success:
        out["path_length_m"] = r.path_length_m
    return out


def stats(runs: list[dict[str, Any]], limit: float) -> dict[str, Any]:
    ok = [r for r in runs if r["success"]]
    times = [r["time_s"] for r in runs]
    out: dict[str, Any] = {
        "runs": len(runs),
        "success_rate": len(ok) / len(runs) if runs else None,
        "within_1s_rate": sum(r["success"] and r["time_s"] <= 1.0 for r in runs) / len(runs) if runs else None,
        "time_s": summary(times),
        "time_s_successful": summary([r["time_s"] for r in ok]),
        "tree_size": summary([r["tree_size"] for r in ok]),
        "path_length_m": summary([r["path_length_m"] for r in ok]),
        "time_limit_s": limit,
    }
    if ok and "footsteps_ok" in ok[0]:
        out["footsteps_ok_rate"] = sum(r["footsteps_ok"] for r in ok) / len(ok)
        out["nf_time_s"] = summary([r["nf_time_s"] for r in ok])
        out["footsteps_time_s"] = summary([r["footsteps_s"] for r in ok])
    return out


def map_problems(name: str, planner: FootstepPlanner, count: int, seed: int) -> tuple[list[tuple[Pose2D, Pose2D]], int]:
    """Feasible start/goal pairs: evenly spread .scen queries, or random pairs on ROS maps.
    Returns (problems, number of queries skipped as infeasible for the footprint)."""
    cs = planner.cspace
    om = cs.omap
    rel, _, scen = MAPS[name]
    problems: list[tuple[Pose2D, Pose2D]] = []
    skipped = 0
    graph = planner.rrt.graph

    def feasible(a: tuple[float, float], b: tuple[float, float]) -> bool:
        if not (cs.point_free(*a) and cs.point_free(*b)):
            return False
        ga, gb = om.world_to_cell(*a), om.world_to_cell(*b)
        if not (cs.free[ga] and cs.free[gb]):
            return False
        return math.isfinite(graph.navigation_function(gb)[ga])

    if scen is not None:
        queries = load_scenarios(data_dir() / scen)
        order = np.linspace(0, len(queries) - 1, len(queries)).astype(int)
        # every len/count-th query, moving on to the next one when a query is infeasible
        stride = max(1, len(queries) // count)
        i = 0
        while len(problems) < count and i < len(queries):
            q = queries[order[i]]
            a, b = q.start_world(om), q.goal_world(om)
            if feasible(a, b):
                yaw = heading_along_nf(planner, a, b)
                problems.append((Pose2D(*a, yaw), Pose2D(*b, 0.0)))
                i = (len(problems)) * stride
            else:
                skipped += 1
                i += 1
        return problems, skipped
    rng = np.random.default_rng(seed)
    free_cells = np.argwhere(cs.free)
    diag = math.hypot(om.width, om.height) * om.resolution
    tries = 0
    while len(problems) < count and tries < 50 * count:
        tries += 1
        ca, cb = free_cells[rng.integers(len(free_cells), size=2)]
        a, b = om.cell_to_world(*ca), om.cell_to_world(*cb)
        if math.dist(a, b) < 0.25 * diag or not feasible(a, b):
            continue
        problems.append((Pose2D(*a, heading_along_nf(planner, a, b)), Pose2D(*b, 0.0)))
    return problems, skipped


def report_vs_adapted(omap, start: Pose2D, goal: Pose2D, args: argparse.Namespace) -> dict[str, Any]:
    """The report's footstep generator and control set against the adapted defaults, on the
    bug trap's NF-RRT plans (docs/report.md): steps per metre, how often the generator places
    every sole, how often the walking controller's own check accepts the plan, and time."""
    from ntuhr_description.errors import InfeasibleFootstep
    from ntuhr_description.feet import FootstepLimits
    from ntuhr_description.gait import check_footsteps
    from ntuhr_planning.controls import control_set
    from ntuhr_planning.footsteps import with_stance_pair

    n = min(args.runs, 50)
    out: dict[str, Any] = {"plans": n, "map": "bug trap", "planner": "NF-RRT, tuned bias"}
    for cname in ("report", "robot"):
        planner = FootstepPlanner(omap, PlannerConfig(rrt=RRTConfig(metric="nf", controls=control_set(cname))))
        planner.rrt.graph  # noqa: B018
        paths, times = [], []
        for i in range(n):
            try:
                r = planner.rrt.plan(start, goal, rng=np.random.default_rng(args.seed * 7919 + i),
                                     time_limit_s=args.time_limit)
            except PlanningError:
                continue
            paths.append(r.path)
            times.append(r.planning_time_s)
        modes: dict[str, Any] = {}
        for mode, limits in (("adapted", FootstepLimits()), ("report", FootstepLimits.report())):
            per_m, walkable, placed, gen_t = [], 0, 0, []
            for path in paths:
                t0 = time.perf_counter()
                try:
                    steps = generate_footsteps(path, limits, planner.cspace)
                except PlanningError:
                    continue
                gen_t.append(time.perf_counter() - t0)
                placed += 1
                length = float(np.hypot(*np.diff(path[:, :2], axis=0).T).sum())
                per_m.append(len(steps) / max(length, 1e-9))
                pair = with_stance_pair(steps, start.as_tuple(), limits)
                try:
                    check_footsteps({f.side: f for f in pair[:2]}, pair[2:])
                    walkable += 1
                except InfeasibleFootstep:
                    pass
            modes[mode] = {"placed_rate": placed / len(paths) if paths else None,
                           "walkable_rate": walkable / len(paths) if paths else None,
                           "steps_per_m": summary(per_m), "generator_time_s": summary(gen_t)}
        out[f"controls_{cname}"] = {"success_rate": len(paths) / n, "planning_time_s": summary(times),
                                    "footsteps": modes}
    return out


def figure5_rows(trap: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    """Figure 5's rows: L2 / NF median time at equal goal bias (main) and at the tuned biases."""
    def row(nf: str, l2: str) -> dict[str, Any]:
        a, b = trap[nf], trap[l2]
        return {"nf": nf, "l2": l2, "nf_median_ms": a["time_s"]["median"] * 1e3,
                "l2_median_ms": b["time_s"]["median"] * 1e3, "nf_success": a["success_rate"],
                "l2_success": b["success_rate"], "ratio_l2_over_nf": b["time_s"]["median"] / a["time_s"]["median"]}

    return {
        "main_equal_bias": {f"{bias:g}": row(f"NF-RRT b{bias:g}", f"L2-RRT b{bias:g}") for bias in EQUAL_BIASES},
        "tuned_bias": row("NF-RRT", "L2-RRT") | {"nf_bias": 0.9, "l2_bias": 0.1},
        "runs": args.runs,
        "time_limit_s": args.time_limit,
        "timing": "per query inside the clock for every planner (ours: NF1 wave and tree; OMPL: space, "
                  "SimpleSetup, planner, solve); the C-space, its point checker (warm cache) and the NF1 graph "
                  "outside, shared by ours and OMPL",
    }


def boxplot(path: Path, groups: dict[str, list[float]], title: str, ylabel: str, log: bool = True) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(groups)), 4.2), dpi=120)
    labels = list(groups)
    ax.boxplot([groups[k] if groups[k] else [np.nan] for k in labels], showfliers=True)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=20, fontsize=8)
    if log:
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


# ------------------------------------------------------------- map preparation and replanning
def map_preparation(map_name: str = "willow", repeats: int = 5, radius_m: float = 0.12) -> dict[str, Any]:
    """What a new map costs before the search starts, beside scipy's Dijkstra on the same grid.

    Ours: the C-space (obstacles inflated by the footprint, cv2) and the whole NF1 field from
    a goal in the middle of the free space (:class:`GridGraph` and its compiled wave), from
    the map array, as ``ntuhr plan`` does for a new map; for the octile field (8-connected,
    the top-level keys) and for the planner's default, Latombe's 4-connected NF1
    (``connectivity_4``). Reference, same run, same grid: ``scipy.sparse.csgraph.dijkstra``
    on the graph of the same free cells with the same connectivity (the graph prebuilt and not
    timed: the Dijkstra alone), and that graph's construction beside.
    Median of ``repeats`` CPU times (less sensitive than wall time to the load of a shared
    machine, which both sides share alike); the first call of the compiled wave (compile or
    cache load) is timed on its own.
    """
    from scipy.sparse import csgraph

    from ntuhr_planning.grid import ConfigurationSpace
    from ntuhr_planning.nf1 import GridGraph

    path, resolution, _ = MAPS[map_name]
    omap = load_map(data_dir() / path, resolution=resolution)
    cs = ConfigurationSpace(omap, footprint_radius_m=radius_m)

    def cpu(fn) -> float:
        t = time.process_time()
        fn()
        return time.process_time() - t

    def one(connectivity: int) -> dict[str, Any]:
        graph = GridGraph(cs.free, connectivity=connectivity)
        goal = tuple(int(v) for v in np.unravel_index(graph.cell_ids[graph.cell_ids.size // 2], cs.shape))
        t0 = time.perf_counter()
        graph.navigation_function(goal)
        first_s = time.perf_counter() - t0

        def ours() -> np.ndarray:
            c = ConfigurationSpace(omap, footprint_radius_m=radius_m)
            return GridGraph(c.free, connectivity=connectivity).navigation_function(goal)

        matrix = graph.matrix
        node = int(graph.node_of[goal[0] * cs.shape[1] + goal[1]])
        ours_s, ref_s, built = [], [], []
        for _ in range(repeats):  # interleaved, so both see the same moments of load
            ours_s.append(cpu(ours))
            ref_s.append(cpu(lambda: csgraph.dijkstra(matrix, directed=True, indices=[node], min_only=True)))
            built.append(cpu(lambda: GridGraph(cs.free, connectivity=connectivity).matrix))
        field = ours()
        ref = csgraph.dijkstra(matrix, directed=True, indices=[node], min_only=True)
        same = bool(np.allclose(field.ravel()[graph.cell_ids], ref, rtol=1e-12, atol=1e-9))
        med = float(np.median(ours_s))
        ref_med = float(np.median(ref_s))
        return {
            "free_cells": int(graph.free_count),
            "ours_cpu_s": summary(ours_s), "scipy_dijkstra_cpu_s": summary(ref_s),
            "scipy_graph_build_cpu_s": summary(built), "first_wave_wall_s": first_s,
            "ratio_ours_over_dijkstra": med / ref_med,
            "ratio_ours_over_graph_and_dijkstra": med / (ref_med + float(np.median(built))),
            "same_field_as_dijkstra": same,
            "met": med <= ref_med and same,
        }

    cspace_s = [cpu(lambda: ConfigurationSpace(omap, footprint_radius_m=radius_m)) for _ in range(repeats)]
    return {"map": map_name, "cells": int(omap.data.size), "connectivity": 8, **one(8),
            "connectivity_4": one(4), "cspace_cpu_s": summary(cspace_s)}


def replan_latency(runs: int = 10) -> dict[str, Any]:
    """A replan on the default bringup's map (300 x 300 cells at 0.02 m, mostly unknown, the
    first goal 1 m ahead): C-space with the robot's footprint cleared, NF1, RRT and footsteps,
    as the planner node does for each goal. Wall times (the target is a wall-clock 100 ms) and
    CPU times (the work itself, whatever the machine's load)."""
    from ntuhr_common.types import OccupancyMap
    from ntuhr_planning.planner import with_disc_free
    from ntuhr_planning.wave import warm_up

    warm_up()  # the compiled wave from numba's cache, as the planner node does at its start
    data = np.full((300, 300), -1, np.int8)
    data[100:200, 150:250] = 0  # what the head cameras have seen ahead
    data[120:128, 205:212] = 100
    omap = OccupancyMap(data=data, resolution=0.02, origin_x=-3.0, origin_y=-3.0)
    config = PlannerConfig(unknown_is_free=True)
    times, cpu, nodes = [], [], []
    for k in range(runs):
        start, goal = Pose2D(0.01 * k, 0.0, 0.0), Pose2D(1.0, 0.0, 0.0)
        t0, c0 = time.perf_counter(), time.process_time()
        planner = FootstepPlanner(with_disc_free(omap, start.x, start.y, config.footprint_radius_m), config)
        plan = planner.plan(start, goal, rng=np.random.default_rng([0, k]), time_limit_s=2.0)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        nodes.append(plan.result.tree_size)
    return {"map": "300x300 at 0.02 m, 1 m goal", "wall_s": summary(times), "cpu_s": summary(cpu),
            "tree_size": summary(nodes), "met": float(np.median(times)) <= 0.1,
            "wall_runs_s": times, "cpu_runs_s": cpu}


_FIRST_PLAN = """
import json, sys, time
import numpy as np
from ntuhr_common.types import OccupancyMap, Pose2D
from ntuhr_planning.planner import FootstepPlanner, PlannerConfig, with_disc_free
import ntuhr_planning.{module} as warm
warm.warm_up()
data = np.full((300, 300), -1, np.int8)
data[100:200, 150:250] = 0
data[120:128, 205:212] = 100
omap = OccupancyMap(data=data, resolution=0.02, origin_x=-3.0, origin_y=-3.0)
t0, c0 = time.perf_counter(), time.process_time()
config = PlannerConfig(unknown_is_free=True)
FootstepPlanner(with_disc_free(omap, 0.0, 0.0, 0.12), config).plan(
    Pose2D(0.0, 0.0, 0.0), Pose2D(1.0, 0.0, 0.0), rng=np.random.default_rng([0, 0]), time_limit_s=2.0)
print(json.dumps({{"wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}}))
"""


def first_plan(repeats: int = 3) -> dict[str, Any]:
    """The first replan of a fresh process (the newcomer's first goal), after the warm-up the
    planner node does today (``ntuhr_planning.wave.warm_up``: the compiled waves only) and after
    ``ntuhr_planning.planner.warm_up`` (OpenCV's import, the C-space, RRT and footsteps once on
    a small map), interleaved, ``repeats`` fresh processes each."""
    import json
    import subprocess

    runs: dict[str, list[dict[str, float]]] = {"wave": [], "planner": []}
    for _ in range(repeats):
        for module in runs:
            out = subprocess.run([sys.executable, "-c", _FIRST_PLAN.format(module=module)], capture_output=True,
                                 text=True, timeout=120, check=True)
            runs[module].append(json.loads(out.stdout.strip().splitlines()[-1]))
    return {f"after_{m}_warm_up": {k: summary([r[k] for r in rs]) for k in ("wall_s", "cpu_s")}
            for m, rs in runs.items()}


def goal_to_plan_ms(log: str) -> list[float]:
    """From a bringup log: for each goal the planner node logged, the wall time [ms] until its
    next ``plan k:`` line (the plan published), when that comes before the next goal and the
    node did not have to wait for something else first (``cannot plan``, ``waiting``, or
    ``stopping`` the walk to plan from standing)."""
    rx = re.compile(r"^\[planner\] \[\w+\] \[(\d+\.\d+)\] \[[^]]+\]: "
                    r"(goal \(|plan \d+:|cannot plan|waiting|stopping)", re.M)
    out: list[float] = []
    since = None
    for m in rx.finditer(log):
        t = float(m.group(1))
        if m.group(2) == "goal (":
            since = t
        elif m.group(2) in ("cannot plan", "waiting", "stopping"):
            since = None
        elif since is not None:
            out.append((t - since) * 1e3)
            since = None
    return out


def replan_while_bringup(duration_s: float = 240.0, runs: int = 10, goal_period_s: float = 60.0) -> dict[str, Any]:
    """:func:`replan_latency` while the default bringup runs and the robot walks, beside the
    same measurement in the same run just before the stack starts (``idle``).

    The bringup is started as ``ntuhr bringup`` (its ROS_DOMAIN_ID from the environment); from
    its 25th second on, goals 1 m ahead and back to the start are sent in turn every
    ``goal_period_s`` (the robot walks to each, then stands), and the replans are timed in this
    process, one batch of ``runs`` a second, until 10 s before the stack stops. From the
    bringup's log, beside: the planner node's own plan lines (``plan k: ... ms``: NF1 and RRT)
    and, per goal, the node's wall time from the goal's arrival to its plan published
    (:func:`goal_to_plan_ms`: C-space, NF1, RRT, footsteps, the worker's hand-off).
    """
    import os
    import signal
    import subprocess

    from ntuhr_bringup.env import child_environment

    env = child_environment()
    idle = replan_latency(runs)
    log_path = out_dir(None, "planning") / "bringup.log"
    busy_wall: list[float] = []
    busy_cpu: list[float] = []
    loads: list[float] = []
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "ntuhr_bringup.cli", "bringup", "--duration", str(duration_s)],
                                env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        t0 = time.monotonic()
        tour = [(1.0, 0.0, 0.0), (0.0, 0.0, 0.0)]
        sent: list[bool] = []
        try:
            while proc.poll() is None and time.monotonic() - t0 < 90.0 and not re.search(
                    r"\[planner\].*: map \d+x\d+", log_path.read_text()):
                time.sleep(1.0)  # the first goal once the planner has a map
            next_goal_s = time.monotonic() - t0
            while proc.poll() is None and time.monotonic() - t0 < duration_s - 10.0:
                if time.monotonic() - t0 >= next_goal_s:
                    goal = tour[len(sent) % 2]
                    sent.append(subprocess.run([sys.executable, "-m", "ntuhr_bringup.cli", "goal", *map(str, goal)],
                                               env=env, timeout=60, capture_output=True, text=True).returncode == 0)
                    next_goal_s += goal_period_s
                r = replan_latency(runs)
                busy_wall += r["wall_runs_s"]
                busy_cpu += r["cpu_runs_s"]
                loads.append(os.getloadavg()[0])
                progress(f"replan while the stack runs: {len(busy_wall)} runs, median "
                         f"{np.median(busy_wall) * 1e3:.1f} ms wall")
                time.sleep(1.0)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
            proc.wait(timeout=60)
    text = log_path.read_text()
    node_ms = [float(m) for m in re.findall(r"plan \d+: .* nodes, ([0-9.]+) ms", text)]
    med = float(np.median(busy_wall)) if busy_wall else None
    return {
        "map": idle["map"], "goals_sent": len(sent), "goals_accepted": sum(sent),
        "idle": {k: idle[k] for k in ("wall_s", "cpu_s")},
        "while_bringup": {"wall_s": summary(busy_wall), "cpu_s": summary(busy_cpu), "loadavg_1min": summary(loads)},
        "planner_node_rrt_ms": node_ms,
        "planner_node_goal_to_plan_ms": goal_to_plan_ms(text),
        "ratio_busy_over_idle_wall": med / idle["wall_s"]["median"] if med is not None else None,
        "met": med is not None and med <= 0.1,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=500, help="bug-trap runs per planner (default 500, as Figure 5)")
    ap.add_argument("--ompl-runs", type=int, default=None, help="bug-trap runs per OMPL planner (default --runs)")
    ap.add_argument("--time-limit", type=float, default=10.0, help="bug-trap time limit per run [s]")
    ap.add_argument("--scenarios", type=int, default=10, help="problems per real map (default 10)")
    ap.add_argument("--map-time-limit", type=float, default=5.0, help="real-map time limit per run [s], every planner")
    ap.add_argument("--maps", default=",".join(MAPS), help="comma-separated subset of " + ",".join(MAPS))
    ap.add_argument("--no-ompl", action="store_true", help="skip the OMPL reference")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", default=None)
    ap.add_argument("--prep-only", action="store_true",
                    help="only the map preparation and replan timings (writes benchmarks/results/planning.json)")
    ap.add_argument("--while-bringup", type=float, default=0.0, metavar="S",
                    help="with --prep-only: also time replans while the default bringup runs S seconds and walks")
    args = ap.parse_args()
    if args.prep_only:
        result = {"benchmark": "planning", "map_preparation": map_preparation(), "replan": replan_latency(),
                  "first_plan": first_plan(),
                  "reference": "scipy.sparse.csgraph.dijkstra on the same grid graph, same run"}
        if args.while_bringup > 0:
            result["replan_while_bringup"] = replan_while_bringup(args.while_bringup)
        emit(result, name="planning")
        return 0
    out = out_dir(args.out, "planning")
    ompl = not args.no_ompl
    if ompl:
        from ntuhr_planning.ompl_reference import ompl_available, seed_ompl

        ompl = ompl_available()
        if ompl:
            seed_ompl(args.seed)
    result: dict[str, Any] = {"benchmark": "planning", "figure": "NTUHR report Figure 5", "seed": args.seed}

    # ------------------------------------------------------------- the bug trap
    omap, start, goal = bug_trap()
    # Figure 5's main row: both metrics with the SAME goal bias, at three values (the ratio
    # depends on it); the second row: each with its own tuned bias (0.9 for NF, 0.1 for L2),
    # which mixes the metric with the bias (the 34x of docs/planning.md).
    ours = {f"{m}-RRT b{b:g}": RRTConfig(metric=m.lower(), goal_bias=b)  # type: ignore[arg-type]
            for b in EQUAL_BIASES for m in ("NF", "L2")}
    ours.update({
        "NF-RRT": RRTConfig(metric="nf"),  # tuned: 0.9
        "L2-RRT": RRTConfig(metric="l2"),  # tuned: 0.1
        "NF-RRT+rc0.1": RRTConfig(metric="nf", random_control_probability=0.1),
        "L2-RRT+rc0.1": RRTConfig(metric="l2", random_control_probability=0.1),
    })
    t0 = time.perf_counter()
    planners = {k: FootstepPlanner(omap, PlannerConfig(rrt=cfg)) for k, cfg in ours.items()}
    for p in planners.values():
        p.rrt.graph  # noqa: B018 - map preprocessing, outside the timed runs
    prep = (time.perf_counter() - t0) / len(planners)
    # Round robin: run i of every planner back to back, so that the load of this shared
    # machine at any moment falls on all planners alike.
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in planners}
    n_ompl = (args.ompl_runs if args.ompl_runs is not None else args.runs) if ompl else 0
    for name in OMPL_PLANNERS if ompl else ():
        runs[f"OMPL {name}"] = []
    if ompl:  # the old set-up, for the difference it made: a fresh checker per run, its cache cold
        runs["OMPL RRTConnect fresh checker"] = []
    for i in progress(range(max(args.runs, n_ompl)), label="bug trap (every planner)"):
        if i < args.runs:
            for name, p in planners.items():
                runs[name].append(run_ours(p, start, goal, args.seed * 100_000 + i, args.time_limit))
        if i < n_ompl:
            for name in OMPL_PLANNERS:
                runs[f"OMPL {name}"].append(
                    run_ompl(planners["NF-RRT"], start, goal, name, args.time_limit, DEFAULT_CONTROLS)
                )
            runs["OMPL RRTConnect fresh checker"].append(
                run_ompl(planners["NF-RRT"], start, goal, "RRTConnect", args.time_limit, DEFAULT_CONTROLS,
                         fresh_checker=True))
    trap = {k: stats(v, args.time_limit) for k, v in runs.items()}
    nf_med = trap["NF-RRT"]["time_s"]["median"]
    l2_med = trap["L2-RRT"]["time_s"]["median"]
    ompl_meds = {k: v["time_s"]["median"] for k, v in trap.items() if k.startswith("OMPL") and "fresh" not in k}
    fastest = min(ompl_meds, key=ompl_meds.get) if ompl_meds else None
    result["bug_trap"] = {
        "map": f"{omap.width}x{omap.height} cells at {omap.resolution} m, start {start.as_tuple()}, goal {goal.as_tuple()}",
        "preprocessing_s": prep,
        "planners": trap,
        "ratio_l2_over_nf_median_time": l2_med / nf_med,
        "fastest_ompl": fastest,
        "ratio_fastest_ompl_over_nf_median_time": (ompl_meds[fastest] / nf_med) if fastest else None,
    }
    result["figure5"] = figure5_rows(trap, args)
    result["report_vs_adapted"] = report_vs_adapted(omap, start, goal, args)
    boxplot(out / "figure5_bugtrap_time.png", {k: [r["time_s"] for r in v] for k, v in runs.items()},
            f"Bug trap: planning time, {args.runs} runs (limit {args.time_limit:g} s)", "planning time [s]")
    boxplot(out / "figure5_bugtrap_tree.png", {k: [r["tree_size"] for r in v if r["success"]] for k, v in runs.items()},
            "Bug trap: tree size (successful runs)", "nodes")
    from ntuhr_planning.plot import plot_plan

    for name in ("NF-RRT", "L2-RRT"):
        p = planners[name]
        r = p.rrt.plan(start, goal, rng=np.random.default_rng(args.seed), time_limit_s=args.time_limit)
        plot_plan(out / f"bugtrap_{name}.png", p.cspace, start=start, goal=goal, tree=r.tree, path=r.path,
                  footsteps=generate_footsteps(r.path, p.config.footsteps, p.cspace),
                  title=f"bug trap, {name}: {r.tree_size} nodes, {r.planning_time_s * 1e3:.0f} ms")

    # ------------------------------------------------------------- the real maps
    maps_out: dict[str, Any] = {}
    per_map_times: dict[str, list[float]] = {}
    root = data_dir()
    wanted = [m for m in args.maps.split(",") if m]
    for name in wanted:
        if name not in MAPS:
            print(f"unknown map {name!r}", file=sys.stderr)
            return 2
        rel, res, _ = MAPS[name]
        if not (root / rel).exists():
            maps_out[name] = {"skipped": f"{root / rel} missing (set NTUHR_DATA)"}
            continue
        om = load_map(root / rel, resolution=res)
        t0 = time.perf_counter()
        cfgs = {"NF-RRT": RRTConfig(metric="nf", controls=WITH_TURN_IN_PLACE),
                "L2-RRT": RRTConfig(metric="l2", controls=WITH_TURN_IN_PLACE)}
        mp = {k: FootstepPlanner(om, PlannerConfig(rrt=c)) for k, c in cfgs.items()}
        t_cs = time.perf_counter() - t0
        t0 = time.perf_counter()
        mp["NF-RRT"].rrt.graph  # noqa: B018
        t_graph = time.perf_counter() - t0
        mp["L2-RRT"].rrt._graph = mp["NF-RRT"].rrt.graph  # same map: share the graph (problem generation only)
        problems, skipped = map_problems(name, mp["NF-RRT"], args.scenarios, args.seed)
        mruns: dict[str, list[dict[str, Any]]] = {k: [] for k in [*mp, *(f"OMPL {o}" for o in OMPL_PLANNERS if ompl)]}
        for i, (s, g) in enumerate(progress(problems, label=f"{name:13s}")):
            for k, p in mp.items():
                mruns[k].append(run_ours(p, s, g, args.seed * 1000 + i, args.map_time_limit))
            if ompl:
                for o in OMPL_PLANNERS:
                    mruns[f"OMPL {o}"].append(run_ompl(mp["NF-RRT"], s, g, o, args.map_time_limit, WITH_TURN_IN_PLACE))
        st = {k: stats(v, args.map_time_limit) for k, v in mruns.items()}
        meds = {k: v["time_s"]["median"] for k, v in st.items() if k.startswith("OMPL") and v["runs"]}
        best = min(meds, key=meds.get) if meds else None
        nf = st["NF-RRT"]["time_s"].get("median")
        maps_out[name] = {
            "grid": f"{om.width}x{om.height} at {om.resolution} m/cell",
            "problems": len(problems),
            "skipped_infeasible_for_footprint": skipped,
            "cspace_s": t_cs / 2,
            "nf1_graph_s": t_graph,
            "planners": st,
            "fastest_ompl": best,
            "ratio_fastest_ompl_over_nf_median_time": (meds[best] / nf) if best and nf else None,
        }
        for k, v in mruns.items():
            per_map_times[f"{name}\n{k}"] = [r["time_s"] for r in v]
    result["maps"] = maps_out
    if per_map_times:
        boxplot(out / "maps_time.png", {k: v for k, v in per_map_times.items() if "L2" not in k},
                f"Real maps: planning time per problem (limit {args.map_time_limit:g} s)", "planning time [s]")

    # ------------------------------------------------------------- targets
    real = {k: v for k, v in maps_out.items() if "planners" in v}
    result["targets"] = {
        "nf_20x_faster_than_l2_on_bug_trap": {
            "ratio": l2_med / nf_med,
            "met": l2_med / nf_med >= 20 and trap["NF-RRT"]["success_rate"] >= trap["L2-RRT"]["success_rate"],
        },
        "nf_100pct_within_1s_on_every_map": {
            k: v["planners"]["NF-RRT"]["within_1s_rate"] for k, v in real.items()
        },
        "nf_faster_than_fastest_ompl": {
            "bug_trap": result["bug_trap"]["ratio_fastest_ompl_over_nf_median_time"],
            **{k: v["ratio_fastest_ompl_over_nf_median_time"] for k, v in real.items()},
        },
    }
    result["map_preparation"] = map_preparation()
    result["replan"] = replan_latency()
    result["ratio"] = l2_med / nf_med
    result["reference"] = "L2-RRT (Figure 5) and the fastest OMPL planner, same problems, same run"
    result["plots"] = sorted(str(p) for p in out.glob("*.png"))
    emit(result, name="planning_fig5")
    return 0


if __name__ == "__main__":
    sys.exit(main())
