"""NF1 equals an exact Dijkstra on the same graph and decreases along its descent."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_planning.nf1 import SQRT2, GridGraph, descend, navigation_function

pytestmark = pytest.mark.unit


def reference_dijkstra(free: np.ndarray, goal: tuple[int, int], connectivity: int, corner_cutting: bool) -> np.ndarray:
    """A plain heapq Dijkstra, cell by cell: the specification NF1 must equal."""
    h, w = free.shape
    dist = np.full((h, w), np.inf)
    dist[goal] = 0.0
    heap = [(0.0, goal)]
    moves = [(0, 1), (1, 0), (0, -1), (-1, 0)]
    if connectivity == 8:
        moves += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr, dc in moves:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w and free[rr, cc]):
                continue
            if dr and dc and not corner_cutting and not (free[r + dr, c] and free[r, c + dc]):
                continue
            nd = d + (SQRT2 if dr and dc else 1.0)
            if nd < dist[rr, cc]:
                dist[rr, cc] = nd
                heapq.heappush(heap, (nd, (rr, cc)))
    return dist


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    shape=st.tuples(st.integers(1, 16), st.integers(1, 16)),
    density=st.floats(0.0, 0.45),
    connectivity=st.sampled_from([4, 8]),
    corner_cutting=st.booleans(),
)
def test_nf1_equals_dijkstra(seed, shape, density, connectivity, corner_cutting) -> None:
    rng = np.random.default_rng(seed)
    free = rng.random(shape) >= density
    cells = np.argwhere(free)
    if cells.size == 0:
        return
    goal = tuple(int(v) for v in cells[rng.integers(len(cells))])
    nf = navigation_function(free, goal, connectivity=connectivity, corner_cutting=corner_cutting)
    ref = reference_dijkstra(free, goal, connectivity, corner_cutting)
    np.testing.assert_array_equal(np.isinf(nf), np.isinf(ref))
    np.testing.assert_allclose(nf[np.isfinite(ref)], ref[np.isfinite(ref)], rtol=0, atol=1e-9)
    assert np.isinf(nf[~free]).all()


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31), connectivity=st.sampled_from([4, 8]))
def test_nf1_strictly_decreases_along_the_descent(seed: int, connectivity: int) -> None:
    rng = np.random.default_rng(seed)
    free = rng.random((20, 24)) >= 0.25
    cells = np.argwhere(free)
    goal = tuple(int(v) for v in cells[0])
    graph = GridGraph(free, connectivity=connectivity)
    nf = graph.navigation_function(goal)
    reachable = np.argwhere(np.isfinite(nf))
    start = tuple(int(v) for v in reachable[-1])
    path = descend(nf, start, connectivity=connectivity)
    values = np.array([nf[c] for c in path])
    assert path[0] == start and path[-1] == goal
    assert (np.diff(values) < 0).all()
    assert all(free[c] for c in path)
    if connectivity == 8:  # the descent's own length is the NF value (an optimal path)
        steps = np.diff(np.array(path), axis=0)
        length = np.where(np.abs(steps).sum(axis=1) == 2, SQRT2, 1.0).sum()
        assert length == pytest.approx(nf[start])


def test_known_values_on_an_open_grid() -> None:
    free = np.ones((5, 5), dtype=bool)
    nf8 = navigation_function(free, (0, 0))
    assert nf8[4, 4] == pytest.approx(4 * math.sqrt(2))
    assert nf8[4, 0] == pytest.approx(4.0)
    assert nf8[2, 4] == pytest.approx(2 * math.sqrt(2) + 2)
    nf4 = navigation_function(free, (0, 0), connectivity=4)
    assert nf4[4, 4] == pytest.approx(8.0)


def test_walled_region_is_inf_and_corners_are_not_cut() -> None:
    free = np.ones((6, 6), dtype=bool)
    free[:, 3] = False
    nf = navigation_function(free, (0, 0))
    assert np.isinf(nf[:, 4:]).all() and np.isinf(nf[:, 3]).all()
    diag = np.ones((2, 2), dtype=bool)
    diag[0, 1] = diag[1, 0] = False
    assert np.isinf(navigation_function(diag, (0, 0))[1, 1])
    assert navigation_function(diag, (0, 0), corner_cutting=True)[1, 1] == pytest.approx(SQRT2)


def test_graph_reused_for_several_goals() -> None:
    free = np.ones((8, 9), dtype=bool)
    free[3, 1:8] = False
    g = GridGraph(free)
    for goal in [(0, 0), (7, 8), (4, 4)]:
        np.testing.assert_allclose(g.navigation_function(goal), reference_dijkstra(free, goal, 8, False))


@pytest.mark.parametrize(
    ("free", "kwargs", "match"),
    [
        (np.ones((3, 3), dtype=np.uint8), {}, "must be a bool array"),
        (np.ones((3, 3, 2), dtype=bool), {}, "non-empty 2-D"),
        (np.ones((0, 3), dtype=bool), {}, "non-empty 2-D"),
        (np.ones((3, 3), dtype=bool), {"connectivity": 6}, "connectivity must be 4 or 8"),
    ],
)
def test_bad_graph_input(free: np.ndarray, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        GridGraph(free, **kwargs)


def test_goal_outside_or_blocked() -> None:
    free = np.ones((3, 3), dtype=bool)
    free[1, 1] = False
    g = GridGraph(free)
    with pytest.raises(ValueError, match=r"goal cell \(5, 0\) lies outside the 3x3 grid"):
        g.navigation_function((5, 0))
    with pytest.raises(ValueError, match=r"goal cell \(1, 1\) is not free"):
        g.navigation_function((1, 1))


def test_descend_from_unreachable_start() -> None:
    nf = np.array([[0.0, np.inf]])
    with pytest.raises(ValueError, match="unreachable"):
        descend(nf, (0, 1))


def test_limited_wave_is_exact_below_its_limit() -> None:
    rng = np.random.default_rng(5)
    free = rng.random((30, 30)) >= 0.2
    goal = tuple(int(v) for v in np.argwhere(free)[0])
    g = GridGraph(free)
    full = g.navigation_function(goal)
    part = g.navigation_function(goal, limit=10.0)
    inside = full <= 10.0
    np.testing.assert_allclose(part[inside], full[inside])
    assert np.isinf(part[~inside]).all()
    with pytest.raises(ValueError, match="limit -1.0 must be >= 0"):
        g.navigation_function(goal, limit=-1.0)
