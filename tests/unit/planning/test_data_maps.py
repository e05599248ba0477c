"""The shared real maps (read in place from $NTUHR_DATA): loaders, NF1 against the Moving AI
optimal lengths, and NF-RRT + footsteps on a sample of their scenarios."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_bringup.datapath import data_dir
from ntuhr_common.maps import load_map, load_scenarios
from ntuhr_common.types import Pose2D
from ntuhr_description.feet import FootstepLimits
from ntuhr_planning.footsteps import (
    MAX_WIDENING_M,  # noqa: E402  (a landing sole may move outward this much)
    sole_points,
    step_metrics,
)
from ntuhr_planning.grid import ConfigurationSpace
from ntuhr_planning.nf1 import GridGraph
from ntuhr_planning.planner import FootstepPlanner, PlannerConfig, heading_along_nf
from ntuhr_planning.rrt import WITH_TURN_IN_PLACE, RRTConfig

MAPS = data_dir() / "maps"
pytestmark = [
    pytest.mark.unit,
    pytest.mark.data,
    pytest.mark.skipif(not MAPS.exists(), reason=f"{MAPS} missing (set NTUHR_DATA)"),
]

MOVINGAI = {
    "dao/den312d": 0.25,
    "dao/den520d": 0.25,
    "room/32room_000": 0.4,
    "maze/maze512-32-0": 0.05,
}


@pytest.mark.parametrize(
    ("rel", "shape", "resolution"),
    [
        ("ros/willow_full/willow-full-0.05.yaml", (1088, 962), 0.05),
        ("ros/nav2_depot/depot.yaml", (307, 604), 0.05),
        ("movingai/dao/den312d.map", (81, 65), 0.05),
        ("movingai/dao/den520d.map", (257, 256), 0.05),
        ("movingai/room/32room_000.map", (512, 512), 0.05),
        ("movingai/maze/maze512-32-0.map", (512, 512), 0.05),
    ],
)
def test_shared_maps_load(rel: str, shape: tuple[int, int], resolution: float) -> None:
    m = load_map(MAPS / rel)
    assert m.data.shape == shape and m.resolution == resolution
    assert set(np.unique(m.data)) <= {-1, 0, 100}
    assert (m.data == 0).mean() > 0.3


def test_willow_has_unknown_cells_and_a_blocked_border_row() -> None:
    m = load_map(MAPS / "ros/willow_full/willow-full-0.05.yaml")
    assert (m.data == -1).sum() > 1000
    cs = ConfigurationSpace(m)
    assert cs.blocked[0].all() and cs.blocked[-1].all()  # the map's edge is a wall for the footprint


@pytest.mark.parametrize("name", list(MOVINGAI))
def test_nf1_reproduces_the_optimal_lengths(name: str) -> None:
    omap = load_map(MAPS / f"movingai/{name}.map", resolution=1.0)
    free = ~omap.blocked()
    graph = GridGraph(free)  # 8-connected, sqrt 2 diagonals, no corner cutting: the .scen convention
    queries = load_scenarios(MAPS / f"movingai/{name}.map.scen")
    pick = sorted({*np.linspace(0, len(queries) - 1, 6).round().astype(int).tolist(), len(queries) - 1})
    for i in pick:
        q = queries[i]
        s = omap.world_to_cell(*q.start_world(omap))
        g = omap.world_to_cell(*q.goal_world(omap))
        nf = graph.navigation_function(g)
        assert nf[s] == pytest.approx(q.optimal_length, abs=0.01), f"query {i}"


@pytest.mark.parametrize("name", list(MOVINGAI))
def test_nf_rrt_solves_sampled_scenarios_with_valid_footsteps(name: str) -> None:
    omap = load_map(MAPS / f"movingai/{name}.map", resolution=MOVINGAI[name])
    planner = FootstepPlanner(omap, PlannerConfig(rrt=RRTConfig(metric="nf", controls=WITH_TURN_IN_PLACE)))
    cs = planner.cspace
    lim = FootstepLimits()
    queries = load_scenarios(MAPS / f"movingai/{name}.map.scen")
    solved = 0
    for i in np.linspace(0, len(queries) - 1, 4).round().astype(int):
        q = queries[i]
        a, b = q.start_world(omap), q.goal_world(omap)
        if not (cs.point_free(*a) and cs.point_free(*b)):
            continue  # the query's start or goal is closer to a wall than the footprint radius
        start = Pose2D(*a, heading_along_nf(planner, a, b))
        plan = planner.plan(start, Pose2D(*b, 0.0), rng=np.random.default_rng(int(i)), time_limit_s=20)
        steps = plan.footsteps
        assert cs.points_free(sole_points(steps, lim, cs.resolution / 3), raw=True).all()
        m = step_metrics(steps, lim)
        assert (m[:, 0] <= lim.step_max2_m + MAX_WIDENING_M + 1e-9).all() and (m[:, 1] <= lim.turn_max2_rad + 1e-9).all()
        # no shorter than the grid optimum (less a cell of slack for the start/goal cell offsets)
        assert plan.result.path_length_m >= q.optimal_length * omap.resolution - 2 * omap.resolution * math.sqrt(2)
        solved += 1
    assert solved >= 3
