"""The compiled NF1 wave against scipy's csgraph Dijkstra on the same grid graph."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csgraph

from ntuhr_planning.nf1 import GridGraph
from ntuhr_planning.synthetic import bug_trap
from ntuhr_planning.wave import grid_wave

pytestmark = pytest.mark.unit


def _random_free(rng, shape, p_blocked):
    free = rng.random(shape) >= p_blocked
    return free


def _reference(graph: GridGraph, cells: list[int], limit: float = np.inf) -> np.ndarray:
    nodes = graph.node_of[cells]
    d = csgraph.dijkstra(graph.matrix, directed=True, indices=nodes, min_only=True, limit=limit)
    out = np.full(graph.free.size, np.inf)
    out[graph.cell_ids] = d
    return out.reshape(graph.shape)


def _same_field(a: np.ndarray, b: np.ndarray) -> None:
    assert np.array_equal(np.isinf(a), np.isinf(b))
    fin = np.isfinite(a)
    # equal-length paths summed in another order differ in the last bits only
    assert np.allclose(a[fin], b[fin], rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("corner_cutting", [False, True])
@pytest.mark.parametrize("p_blocked", [0.0, 0.25, 0.45])
def test_wave_equals_csgraph_dijkstra_on_random_grids(p_blocked, corner_cutting):
    rng = np.random.default_rng(int(100 * p_blocked) + corner_cutting)
    free = _random_free(rng, (47, 61), p_blocked)
    graph = GridGraph(free, corner_cutting=corner_cutting)
    seeds = rng.choice(graph.cell_ids, size=3, replace=False)
    for k in (1, 3):
        ours = grid_wave(free, seeds[:k], corner_cutting=corner_cutting)
        _same_field(ours, _reference(graph, list(seeds[:k])))


def test_wave_with_a_limit_stops_there_and_is_exact_below_it():
    omap = bug_trap(size_m=4.0)[0]
    free = ~omap.blocked()
    graph = GridGraph(free)
    seed = graph.cell_ids[graph.cell_ids.size // 2]
    full = _reference(graph, [seed])
    cut = grid_wave(free, [seed], limit=20.0)
    below = full <= 20.0
    assert np.allclose(cut[below], full[below], rtol=1e-12)
    assert np.all(np.isinf(cut[~below]))


def test_graph_navigation_function_uses_the_wave_and_matches_the_reference():
    rng = np.random.default_rng(7)
    free = _random_free(rng, (120, 90), 0.3)
    graph = GridGraph(free)
    r, c = np.divmod(graph.cell_ids[5], 90)
    nf = graph.navigation_function((int(r), int(c)))
    assert graph._matrix is None  # the 8-connected wave never built the sparse graph
    _same_field(nf, _reference(graph, [int(graph.cell_ids[5])]))


@pytest.mark.parametrize("p_blocked", [0.0, 0.3, 0.5])
def test_four_connected_wave_equals_csgraph_on_random_grids_with_and_without_a_limit(p_blocked):
    rng = np.random.default_rng(int(100 * p_blocked) + 11)
    free = _random_free(rng, (53, 41), p_blocked)
    graph = GridGraph(free, connectivity=4)
    seeds = rng.choice(graph.cell_ids, size=3, replace=False)
    for k in (1, 3):
        for limit in (np.inf, 9.0):
            ours = grid_wave(free, seeds[:k], connectivity=4, limit=limit)
            assert np.array_equal(ours, _reference(graph, list(seeds[:k]), limit=limit))  # integers: exact


def test_four_connected_navigation_function_builds_no_graph():
    free = np.ones((30, 20), bool)
    free[10, 2:] = False
    graph = GridGraph(free, connectivity=4)
    nf = graph.navigation_function((0, 19))
    assert graph._matrix is None
    assert nf[11, 19] == 18 + 11 + 18  # round the wall's open end at column 1, not 11 straight down
    assert np.isinf(nf[10, 5])  # in the wall


def test_four_connected_fields_are_unit_step_counts():
    free = np.ones((9, 9), bool)
    nf = grid_wave(free, [4 * 9 + 4], connectivity=4)
    rr, cc = np.mgrid[0:9, 0:9]
    assert np.array_equal(nf, np.abs(rr - 4) + np.abs(cc - 4))


@pytest.mark.parametrize(("seeds", "kwargs", "match"), [
    ([], {}, "at least one seed"),
    ([0], {}, "free cell"),
    ([5], {"connectivity": 6}, "connectivity"),
    ([5], {"limit": -1.0}, "limit"),
])
def test_bad_input_is_refused(seeds, kwargs, match):
    free = np.ones((4, 4), bool)
    free[0, 0] = False
    with pytest.raises(ValueError, match=match):
        grid_wave(free, seeds, **kwargs)
