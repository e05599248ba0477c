"""The NF1 wave on the grid itself, compiled: Dijkstra over free cells without a graph.

:class:`~ntuhr_planning.nf1.GridGraph` used to build a sparse matrix of the free cells
(a neighbour table and CSR arrays: most of a second on a 1 M-cell map) and run
``scipy.sparse.csgraph.dijkstra`` on it. Here the neighbours of a cell are its 8 (or 4)
grid neighbours, found by index arithmetic, and the wave is Dijkstra with Dial's buckets
(exact here: the bucket width is the smallest step cost) in ``numba`` (``cache=True``:
compiled once per machine, ~1-2 s, then loaded from the cache).
The costs are the same graph's (1 straight, sqrt 2 diagonal; a diagonal step needs both
orthogonal neighbours free unless ``corner_cutting``), so the field equals csgraph's up to
the rounding of equal-length sums (tests/unit/planning/test_wave.py).
"""

from __future__ import annotations

import math

from ntuhr_bringup.numba_cache import configure

configure(__file__)  # a read-only install caches under $XDG_CACHE_HOME (before numba loads)

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

SQRT2 = math.sqrt(2.0)


@njit(cache=True, nogil=True)
def _wave(free, seeds, limit, connectivity, corner_cutting):  # pragma: no cover - compiled
    h, w = free.shape
    # a blocked border of one cell: no bounds checks, neighbours are flat offsets
    wp = w + 2
    n = (h + 2) * wp
    ok = np.zeros(n, np.bool_)
    for r in range(h):
        base = (r + 1) * wp + 1
        for q in range(w):
            ok[base + q] = free[r, q]
    dist = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    # Dial's buckets of width 1, the smallest step cost: a cell of bucket k (cost in [k, k+1))
    # got its final cost from a predecessor at least 1 cheaper, i.e. from an earlier bucket, so
    # a whole bucket is final when its turn comes, in any order, and no heap is needed. A step
    # from bucket k lands in bucket k+1 or k+2: three rotating buckets suffice.
    cap = max(64, 2 * (h + w))
    buckets = np.empty((3, cap), np.int64)
    counts = np.zeros(3, np.int64)
    off = np.array([1, wp, -1, -wp, wp + 1, wp - 1, -wp + 1, -wp - 1])
    ortho_a = np.array([0, 0, 0, 0, wp, wp, -wp, -wp])  # the two orthogonal cells a diagonal passes
    ortho_b = np.array([0, 0, 0, 0, 1, -1, 1, -1])
    for s0 in seeds:
        s = (s0 // w + 1) * wp + s0 % w + 1
        if dist[s] == 0.0:
            continue
        dist[s] = 0.0
        if counts[0] == cap:
            grown = np.empty((3, 2 * cap), np.int64)
            grown[:, :cap] = buckets
            buckets, cap = grown, 2 * cap
        buckets[0, counts[0]] = s
        counts[0] += 1
    k = 0
    while counts[0] + counts[1] + counts[2] > 0:
        if k > limit:
            break
        slot = k % 3
        i = 0
        while i < counts[slot]:
            c = buckets[slot, i]
            i += 1
            if done[c]:
                continue
            d = dist[c]
            if d > limit:
                continue
            done[c] = True
            for j in range(connectivity):
                m = c + off[j]
                if not ok[m]:
                    continue
                if j >= 4:
                    if not corner_cutting and not (ok[c + ortho_a[j]] and ok[c + ortho_b[j]]):
                        continue
                    nd = d + SQRT2
                else:
                    nd = d + 1.0
                if nd < dist[m]:  # never true for a final cell
                    dist[m] = nd
                    b = int(nd) % 3
                    if counts[b] == cap:
                        grown = np.empty((3, 2 * cap), np.int64)
                        grown[:, :cap] = buckets
                        buckets, cap = grown, 2 * cap
                    buckets[b, counts[b]] = m
                    counts[b] += 1
        counts[slot] = 0
        k += 1
    out = np.empty((h, w), np.float64)
    for r in range(h):
        base = (r + 1) * wp + 1
        for q in range(w):
            v = dist[base + q]
            out[r, q] = v if v <= limit else np.inf
    return out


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
    return _wave(free, seeds, float(limit), int(connectivity), bool(corner_cutting))


def warm_up() -> float:
    """Compile (first use on this machine) or load the wave from numba's cache, on a 3x3 grid;
    returns the seconds it took, so that a node pays it at start and not on its first goal."""
    import time

    t0 = time.perf_counter()
    grid_wave(np.ones((3, 3), bool), np.array([4]))
    return time.perf_counter() - t0
