"""The same seed gives the same tree and the same plan: fingerprints pinned before
``RRTPlanner.plan`` was split into named parts (every path through the search: NF and L2
metrics, random-input extension, turning in place, the octile field, exhaustion, timeout)."""

from __future__ import annotations

import hashlib
import itertools

import numpy as np
import pytest

from ntuhr_common.types import OccupancyMap, Pose2D
from ntuhr_planning.errors import NoPathFound, PlanningError, PlanningTimeout
from ntuhr_planning.grid import ConfigurationSpace
from ntuhr_planning.planner import with_disc_free
from ntuhr_planning.rrt import WITH_TURN_IN_PLACE, RRTConfig, RRTPlanner, Tree
from ntuhr_planning.synthetic import bug_trap

pytestmark = pytest.mark.unit


def tree_digest(tree: Tree) -> str:
    """sha256 (first 16 hex digits) of the tree: poses rounded to 1e-6, parents and controls exact."""
    h = hashlib.sha256()
    for a in (np.round(tree.x, 6), np.round(tree.y, 6), np.round(tree.yaw, 6)):
        h.update(np.ascontiguousarray(a + 0.0, dtype=np.float64).tobytes())  # + 0.0: no -0.0
    h.update(np.asarray(tree.parent, np.int64).tobytes())
    h.update(np.asarray(tree.control, np.int64).tobytes())
    return h.hexdigest()[:16]


def default_map_problem() -> tuple[ConfigurationSpace, Pose2D, Pose2D]:
    """The default bringup's map (300 x 300 at 0.02 m, mostly unknown), the first goal 1 m ahead."""
    data = np.full((300, 300), -1, np.int8)
    data[100:200, 150:250] = 0
    data[120:128, 205:212] = 100
    omap = OccupancyMap(data=data, resolution=0.02, origin_x=-3.0, origin_y=-3.0)
    start = Pose2D(0.0, 0.0, 0.0)
    return ConfigurationSpace(with_disc_free(omap, 0.0, 0.0, 0.12), unknown_is_free=True), start, Pose2D(1.0, 0.0, 0.0)


def closed_box_problem() -> tuple[ConfigurationSpace, Pose2D, Pose2D]:
    """A 1.2 m room whose goal sits in a closed box: the L2 search exhausts every node."""
    data = np.zeros((24, 24), np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[12:22, 12:22] = 100
    data[14:20, 14:20] = 0
    omap = OccupancyMap(data=data, resolution=0.05)
    return ConfigurationSpace(omap, footprint_radius_m=0.1), Pose2D(0.3, 0.3, 0.0), Pose2D(0.85, 0.85, 0.0)


def counting_clock():
    ticks = itertools.count()
    return lambda: float(next(ticks))


def run_case(name: str) -> dict:
    trap_omap, trap_start, trap_goal = bug_trap()
    small_omap, small_start, small_goal = bug_trap(size_m=4.0, cavity_m=1.5, opening_m=0.6)
    kwargs: dict = {"time_limit_s": 10.0}
    if name == "trap_nf":
        cs, s, g, cfg, seed = ConfigurationSpace(trap_omap), trap_start, trap_goal, RRTConfig(), 3
    elif name == "trap_l2":
        cs, s, g, cfg, seed = ConfigurationSpace(small_omap), small_start, small_goal, RRTConfig(metric="l2"), 5
    elif name == "trap_nf_random_input_turn_in_place":
        cfg = RRTConfig(controls=WITH_TURN_IN_PLACE, random_control_probability=0.3)
        cs, s, g, seed = ConfigurationSpace(trap_omap), trap_start, trap_goal, 7
    elif name == "trap_nf_octile":
        cs, s, g, cfg, seed = ConfigurationSpace(small_omap), small_start, small_goal, RRTConfig(connectivity=8), 11
    elif name == "trap_l2_random_input":
        cfg = RRTConfig(metric="l2", random_control_probability=0.5, prune_revisits=False)
        cs, s, g, seed = ConfigurationSpace(small_omap), small_start, small_goal, 13
    elif name == "default_map_replan":
        (cs, s, g), cfg, seed = default_map_problem(), RRTConfig(controls=WITH_TURN_IN_PLACE), 0
    elif name == "closed_box_l2_exhausted":
        (cs, s, g), cfg, seed = closed_box_problem(), RRTConfig(metric="l2", revisit_cell_m=0.1, heading_bins=8), 17
    elif name == "trap_l2_timeout":
        cfg = RRTConfig(metric="l2", check_every=8)
        cs, s, g, seed = ConfigurationSpace(trap_omap), trap_start, trap_goal, 19
        kwargs = {"time_limit_s": 40.0, "clock": counting_clock()}
    else:
        raise KeyError(name)
    try:
        r = RRTPlanner(cs, cfg).plan(s, g, rng=np.random.default_rng(seed), **kwargs)
    except PlanningError as exc:
        return {"error": type(exc).__name__, "iterations": exc.stats["iterations"],
                "tree_size": exc.stats["tree_size"], "tree": tree_digest(exc.stats["tree"])}
    return {"iterations": r.iterations, "tree_size": r.tree_size, "tree": tree_digest(r.tree),
            "controls": hashlib.sha256(bytes(r.stats["controls"])).hexdigest()[:12], "path_length_m": round(r.path_length_m, 9),
            "path_end": [round(float(v), 9) for v in r.path[-2]]}


EXPECTED: dict[str, dict] = {
    "trap_nf": {
        "iterations": 120,
        "tree_size": 120,
        "tree": "91c8df328c7ea64a",
        "controls": "1560d81d3682",
        "path_length_m": 11.795875978,
        "path_end": [6.842344328, 3.941921484, -2.617993878],
    },
    "trap_l2": {
        "iterations": 861,
        "tree_size": 741,
        "tree": "9b76274166f68503",
        "controls": "8e238242e625",
        "path_length_m": 8.04447768,
        "path_end": [3.433752382, 2.063880881, -2.617993878],
    },
    "trap_nf_random_input_turn_in_place": {
        "iterations": 182,
        "tree_size": 183,
        "tree": "1b27b65822601b8a",
        "controls": "1c85075ab0e8",
        "path_length_m": 11.273642231,
        "path_end": [6.835011833, 4.055525435, -2.094395102],
    },
    "trap_nf_octile": {
        "iterations": 137,
        "tree_size": 136,
        "tree": "c2ea832d88ff4286",
        "controls": "a7dbe009c58b",
        "path_length_m": 7.770989574,
        "path_end": [3.424494496, 2.042986602, 3.141592654],
    },
    "trap_l2_random_input": {
        "iterations": 1253,
        "tree_size": 1109,
        "tree": "a1fa98a0d9e981f1",
        "controls": "e394bfaa2a0a",
        "path_length_m": 8.535861914,
        "path_end": [3.476866398, 2.085336268, -0.523598776],
    },
    "default_map_replan": {
        "iterations": 8,
        "tree_size": 9,
        "tree": "180c11640a2f8d5e",
        "controls": "af5570f5a181",
        "path_length_m": 1.0,
        "path_end": [0.96, 0.0, 0.0],
    },
    "closed_box_l2_exhausted": {
        "error": "NoPathFound",
        "iterations": 155,
        "tree_size": 100,
        "tree": "f5df374e4d18c1bb",
    },
    "trap_l2_timeout": {
        "error": "PlanningTimeout",
        "iterations": 328,
        "tree_size": 284,
        "tree": "9171a28a3d2b9609",
    },
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_same_seed_same_tree_and_plan(name: str) -> None:
    assert run_case(name) == EXPECTED[name]


def test_the_error_cases_end_as_pinned() -> None:
    assert EXPECTED["closed_box_l2_exhausted"]["error"] == NoPathFound.__name__
    assert EXPECTED["trap_l2_timeout"]["error"] == PlanningTimeout.__name__
