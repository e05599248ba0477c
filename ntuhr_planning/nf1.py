"""NF1, the wavefront navigation function (report, section 1, Table 3).

NF1 assigns every free cell its shortest-path cost to the goal over the free cells; cells
the wave cannot reach get ``inf``. The wave runs on the grid itself, compiled
(:mod:`ntuhr_planning.wave`, no graph to build): 4-connected with unit costs (Latombe's
original NF1, a breadth-first search), or an exact Dijkstra, 8-connected with Euclidean step
costs (1 and sqrt 2; a diagonal step may not cut an obstacle corner, the Moving AI
convention). :class:`GridGraph` also gives the free cells' sparse graph, built with array
shifts on demand, for ``scipy.sparse.csgraph`` references in tests and benchmarks.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse

from .wave import grid_wave

SQRT2 = math.sqrt(2.0)


class GridGraph:
    """The free cells of a grid as a sparse weighted graph.

    Parameters
    ----------
    free : (H, W) bool array
        True where the robot may be.
    connectivity : 4 or 8
    corner_cutting : bool
        8-connected only: allow a diagonal step between two blocked orthogonal neighbours'
        corner (False, the default, forbids it when either orthogonal neighbour is blocked).
    """

    def __init__(self, free: np.ndarray, *, connectivity: int = 8, corner_cutting: bool = False) -> None:
        free = np.asarray(free)
        if free.ndim != 2 or free.size == 0:
            raise ValueError(f"free must be a non-empty 2-D array, got shape {free.shape}")
        if free.dtype != bool:
            raise ValueError(f"free must be a bool array, got {free.dtype}")
        if connectivity not in (4, 8):
            raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
        self.free = free
        self.shape: tuple[int, int] = free.shape  # type: ignore[assignment]
        self.connectivity = connectivity
        self.corner_cutting = corner_cutting
        self.free_count = int(np.count_nonzero(free))
        self._cell_ids: np.ndarray | None = None
        self._node_of: np.ndarray | None = None
        self._matrix: sparse.csr_matrix | None = None

    @property
    def cell_ids(self) -> np.ndarray:
        """(n,) flat cell index of each graph node (built on first use)."""
        if self._cell_ids is None:
            self._cell_ids = np.flatnonzero(self.free.ravel())
        return self._cell_ids

    @property
    def node_of(self) -> np.ndarray:
        """(H*W,) graph node of each flat cell index, -1 where blocked (built on first use)."""
        if self._node_of is None:
            node_of = np.full(self.free.size, -1, dtype=np.int64)
            node_of[self.cell_ids] = np.arange(self.cell_ids.size)
            self._node_of = node_of
        return self._node_of

    @property
    def matrix(self) -> sparse.csr_matrix:
        """The (n, n) CSR adjacency of the free cells (built on first use: the waves run on the
        grid itself and never need it; ``scipy.sparse.csgraph`` references do)."""
        if self._matrix is None:
            self._matrix = self._build_matrix()
        return self._matrix

    def _build_matrix(self) -> sparse.csr_matrix:
        h, w = self.shape
        # Neighbour table (n, K): row i lists node i's neighbours in a fixed direction order, so
        # the CSR arrays come straight out of a boolean mask, with no COO sort. Flat indices
        # into a padded grid (1-D takes, several times faster than 2-D fancy indexing).
        dirs = [(0, 1), (1, 0), (0, -1), (-1, 0)]
        if self.connectivity == 8:
            dirs += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
        wp = w + 2
        padded = np.full((h + 2) * wp, -1, dtype=np.int64)
        rr, cc = np.divmod(self.cell_ids, w)
        at = (rr + 1) * wp + (cc + 1)
        padded[at] = np.arange(self.cell_ids.size)
        nbr = np.empty((self.cell_ids.size, len(dirs)), dtype=np.int64)
        for k, (dr, dc) in enumerate(dirs):
            col = padded.take(at + dr * wp + dc)
            if dr and dc and not self.corner_cutting:
                # both orthogonal neighbours must be free
                col = np.where((padded.take(at + dr * wp) >= 0) & (padded.take(at + dc) >= 0), col, -1)
            nbr[:, k] = col
        weights = np.array([SQRT2 if dr and dc else 1.0 for dr, dc in dirs])
        valid = nbr >= 0
        indptr = np.zeros(self.cell_ids.size + 1, dtype=np.int64)
        np.cumsum(valid.sum(axis=1), out=indptr[1:])
        data = np.broadcast_to(weights, nbr.shape)[valid]
        n = self.cell_ids.size
        return sparse.csr_matrix((data, nbr[valid], indptr), shape=(n, n))

    def navigation_function(self, goal_cell: tuple[int, int], *, limit: float = np.inf) -> np.ndarray:
        """NF1 from ``goal_cell`` (row, col): (H, W) float64 [cells], inf where unreachable or blocked.

        With a finite ``limit`` [cells] the wave stops there (cells farther are inf), as
        navfn stops its wavefront once the start is reached: the values below it are exact.
        """
        h, w = self.shape
        r, c = int(goal_cell[0]), int(goal_cell[1])
        if not (0 <= r < h and 0 <= c < w):
            raise ValueError(f"goal cell {goal_cell} lies outside the {h}x{w} grid")
        if not self.free[r, c]:
            raise ValueError(f"goal cell {goal_cell} is not free")
        return self._field([r * w + c], limit)

    def navigation_function_from(self, cells: list[tuple[int, int]], *, limit: float = np.inf) -> np.ndarray:
        """NF1 with several goal cells (the distance to the nearest); blocked or outside cells are ignored.
        Raises ValueError when none is free."""
        h, w = self.shape
        flat = sorted({int(r) * w + int(c) for r, c in cells if 0 <= r < h and 0 <= c < w and self.free[r, c]})
        if not flat:
            raise ValueError(f"none of the goal cells {cells} is free")
        return self._field(flat, limit)

    def _field(self, cells: list[int], limit: float = np.inf) -> np.ndarray:
        """The field from free flat cell indices ``cells``."""
        if not limit >= 0:
            raise ValueError(f"limit {limit} must be >= 0 [cells]")
        return grid_wave(self.free, np.asarray(cells, dtype=np.int64), limit=limit,
                         connectivity=self.connectivity, corner_cutting=self.corner_cutting)


def navigation_function(
    free: np.ndarray, goal_cell: tuple[int, int], *, connectivity: int = 8, corner_cutting: bool = False
) -> np.ndarray:
    """NF1 over ``free`` ((H, W) bool) from ``goal_cell``: (H, W) float64 [cells], inf unreachable.

    Builds the graph each call; keep a :class:`GridGraph` to plan many goals on one map.
    """
    return GridGraph(free, connectivity=connectivity, corner_cutting=corner_cutting).navigation_function(goal_cell)


def descend(
    nf: np.ndarray, start_cell: tuple[int, int], *, connectivity: int = 8, corner_cutting: bool = False
) -> list[tuple[int, int]]:
    """Follow NF1 downhill from ``start_cell`` to its zero: the cell path, start first.

    Each step takes the graph edge that minimises ``step cost + NF1`` of the neighbour (with
    an exact field, a shortest path), so NF1 strictly decreases along it. Use the same
    ``connectivity`` and ``corner_cutting`` as for the field. Raises ValueError if the start is
    unreachable (inf).
    """
    h, w = nf.shape
    r, c = int(start_cell[0]), int(start_cell[1])
    if not (0 <= r < h and 0 <= c < w) or not math.isfinite(nf[r, c]):
        raise ValueError(f"start cell {start_cell} is blocked or unreachable (NF1 = inf)")
    steps = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if connectivity == 8:
        steps += [(-1, -1), (-1, 1), (1, -1), (1, 1)]

    def passable(rr: int, cc: int) -> bool:
        return 0 <= rr < h and 0 <= cc < w and math.isfinite(nf[rr, cc])

    path = [(r, c)]
    while nf[r, c] > 0:
        best, best_val = None, math.inf
        for dr, dc in steps:
            rr, cc = r + dr, c + dc
            if not passable(rr, cc) or nf[rr, cc] >= nf[r, c]:
                continue
            if dr and dc and not corner_cutting and not (passable(r + dr, c) and passable(r, c + dc)):
                continue
            val = nf[rr, cc] + (SQRT2 if dr and dc else 1.0)
            if val < best_val:
                best, best_val = (rr, cc), val
        if best is None:  # cannot happen on a Dijkstra field; guard against a foreign array
            raise ValueError(f"NF has a local minimum at cell {(r, c)}")
        r, c = best
        path.append(best)
    return path
