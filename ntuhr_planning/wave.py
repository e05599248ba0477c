"""The NF1 wave on the grid itself, compiled: shortest paths over free cells without a graph.

:class:`~ntuhr_planning.nf1.GridGraph` used to build a sparse matrix of the free cells
(a neighbour table and CSR arrays: 0.1-0.2 s on a 1 M-cell map) and run
``scipy.sparse.csgraph`` on it. Here the neighbours of a cell are its 4 (or 8) grid
neighbours, flat offsets into a copy of the grid with a blocked border, and the wave is, in
``numba`` (``cache=True``: compiled once per machine, a few seconds, then loaded from the
cache; ``ntuhr_bringup.kernels`` warms it):

* 4-connected, unit costs (Latombe's NF1): a breadth-first search with one flat int32 queue;
* 8-connected, costs 1 and sqrt 2: Dijkstra with one FIFO queue per step cost, exact with no
  heap (the labels pushed onto each queue never decrease).

The costs are the same graph's (a diagonal step needs both orthogonal neighbours free unless
``corner_cutting``), so the field equals csgraph's up to the rounding of equal-length sums
(tests/unit/planning/test_wave.py).
"""

from __future__ import annotations

import math

from ntuhr_bringup.numba_cache import configure

configure(__file__)  # a read-only install caches under $XDG_CACHE_HOME (before numba loads)

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

SQRT2 = math.sqrt(2.0)


def _padded(free: np.ndarray) -> np.ndarray:
    """(H + 2) * (W + 2) flat uint8 copy of ``free`` with a blocked border of one cell, so that
    the kernels need no bounds checks: a cell's neighbours are flat offsets."""
    return np.pad(free.view(np.uint8), 1).ravel()


@njit(cache=True, nogil=True)
def _bfs(ok, w, seeds, limit):  # pragma: no cover - compiled
    # Unit step costs: Dijkstra is a breadth-first search, a cell's first label is final, and
    # one flat FIFO holds every cell once (the queue is the visit order).
    wp = w + 2
    dist = np.full(ok.size, np.inf)
    queue = np.empty(ok.size, np.int32)
    tail = 0
    for s0 in seeds:
        s = (s0 // w + 1) * wp + s0 % w + 1
        if dist[s] == 0.0:
            continue
        dist[s] = 0.0
        queue[tail] = s
        tail += 1
    head = 0
    while head < tail:
        c = queue[head]
        head += 1
        nd = dist[c] + 1.0
        if nd > limit:  # labels leave the queue in order: every later one is larger
            break
        for m in (c + 1, c - 1, c + wp, c - wp):
            if ok[m] and dist[m] == np.inf:
                dist[m] = nd
                queue[tail] = m
                tail += 1
    return dist


@njit(cache=True, nogil=True)
def _octile(ok, w, seeds, limit, corner_cutting):  # pragma: no cover - compiled
    # Two step costs (1 and sqrt 2): Dijkstra with one FIFO per cost. Labels leave the search
    # in non-decreasing order, so the labels pushed onto each FIFO (label + its cost) never
    # decrease: the least open label is at the head of one of the two, and no heap is needed.
    # A cell is pushed only when its label improves; an entry whose label is no longer the
    # cell's is stale and skipped. Each cell is settled once and pushes at most 4 per FIFO.
    wp = w + 2
    n = ok.size
    dist = np.full(n, np.inf)
    free_count = 0
    for i in range(n):
        free_count += ok[i]
    q1 = np.empty(4 * free_count + seeds.size, np.int32)
    d1 = np.empty(4 * free_count + seeds.size, np.float64)
    q2 = np.empty(4 * free_count, np.int32)
    d2 = np.empty(4 * free_count, np.float64)
    h1 = t1 = h2 = t2 = 0
    for s0 in seeds:
        s = (s0 // w + 1) * wp + s0 % w + 1
        if dist[s] == 0.0:
            continue
        dist[s] = 0.0
        q1[t1] = s
        d1[t1] = 0.0
        t1 += 1
    diagonal = (wp + 1, wp - 1, -wp + 1, -wp - 1)
    while True:
        if h1 < t1 and (h2 == t2 or d1[h1] <= d2[h2]):
            c = q1[h1]
            d = d1[h1]
            h1 += 1
        elif h2 < t2:
            c = q2[h2]
            d = d2[h2]
            h2 += 1
        else:
            break
        if d > dist[c]:  # stale: the cell was reached cheaper since
            continue
        if d > limit:  # every open label is at least this
            break
        nd = d + 1.0
        for m in (c + 1, c - 1, c + wp, c - wp):
            if ok[m] and nd < dist[m]:
                dist[m] = nd
                q1[t1] = m
                d1[t1] = nd
                t1 += 1
        nd = d + SQRT2
        for j in range(4):
            m = c + diagonal[j]
            if not ok[m] or nd >= dist[m]:
                continue
            # the two orthogonal cells the diagonal passes: c + row step and c + column step
            if not corner_cutting and not (ok[c + (wp if j < 2 else -wp)] and ok[c + (1 if j % 2 == 0 else -1)]):
                continue
            dist[m] = nd
            q2[t2] = m
            d2[t2] = nd
            t2 += 1
    return dist


def grid_wave(free: np.ndarray, seeds: np.ndarray, *, limit: float = np.inf, connectivity: int = 8,
              corner_cutting: bool = False) -> np.ndarray:
    """Shortest-path cost [cells] from the nearest seed to every free cell.

    Parameters
    ----------
    free : (H, W) bool array, the cells the wave may enter.
    seeds : (K,) int array of flat cell indices (row * W + col), all free, K >= 1.
    limit : costs above it come back inf (the wave stops there; the values below are exact).
    connectivity : 8 (steps 1 and sqrt 2) or 4 (unit steps).
    corner_cutting : 8-connected only: allow a diagonal step past a blocked orthogonal neighbour.

    Returns
    -------
    (H, W) float64, inf where blocked, unreachable or beyond ``limit``.
    """
    free = np.ascontiguousarray(free, dtype=bool)
    seeds = np.ascontiguousarray(seeds, dtype=np.int64).ravel()
    if free.ndim != 2 or free.size == 0:
        raise ValueError(f"free must be a non-empty 2-D array, got shape {free.shape}")
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    if seeds.size == 0:
        raise ValueError("the wave needs at least one seed cell")
    if seeds.min() < 0 or seeds.max() >= free.size or not free.ravel()[seeds].all():
        raise ValueError("every seed must be a free cell of the grid")
    if not limit >= 0:
        raise ValueError(f"limit {limit} must be >= 0 [cells]")
    h, w = free.shape
    ok = _padded(free)
    if connectivity == 4:
        dist = _bfs(ok, w, seeds, float(limit))
    else:
        dist = _octile(ok, w, seeds, float(limit), bool(corner_cutting))
    out = dist.reshape(h + 2, w + 2)[1:-1, 1:-1].copy()
    if limit < np.inf:
        out[out > limit] = np.inf  # labels the search left open beyond the limit
    return out


def warm_up() -> float:
    """Compile (first use on this machine) or load both waves from numba's cache, on a 3x3
    grid; returns the seconds it took, so that a node pays it at start and not on its first goal."""
    import time

    t0 = time.perf_counter()
    for connectivity in (4, 8):
        grid_wave(np.ones((3, 3), bool), np.array([4]), connectivity=connectivity)
    return time.perf_counter() - t0
