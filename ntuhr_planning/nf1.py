"""NF1, the wavefront navigation function (report, section 1, Table 3).

NF1 assigns every free cell its shortest-path cost to the goal over the free cells; cells
the wave cannot reach get ``inf``. Here the wave is an exact Dijkstra: 8-connected with
Euclidean step costs (1 and sqrt 2; a diagonal step may not cut an obstacle corner, the
Moving AI convention) or 4-connected with unit costs (Latombe's original NF1, computed as
a breadth-first search: several times faster than the weighted wave). The graph of free
cells is built with array shifts, not a loop over cells, and kept per grid
(:class:`GridGraph`) so that a new goal on the same map costs one wave
(``scipy.sparse.csgraph``, compiled) and nothing else.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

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
        h, w = free.shape
        flat = free.ravel()
        self.cell_ids = np.flatnonzero(flat)  # graph node -> flat cell index
        self.node_of = np.full(h * w, -1, dtype=np.int64)  # flat cell index -> graph node
        self.node_of[self.cell_ids] = np.arange(self.cell_ids.size)
        node_grid = self.node_of.reshape(h, w)

        # Neighbour table (n, K): row i lists node i's neighbours in a fixed direction order, so
        # the CSR arrays come straight out of a boolean mask, with no COO sort.
        dirs = [(0, 1), (1, 0), (0, -1), (-1, 0)]
        if connectivity == 8:
            dirs += [(1, 1), (1, -1), (-1, 1), (-1, -1)]
        padded = np.full((h + 2, w + 2), -1, dtype=np.int64)
        padded[1:-1, 1:-1] = node_grid
        rr, cc = np.divmod(self.cell_ids, w)
        rr += 1
        cc += 1
        nbr = np.empty((self.cell_ids.size, len(dirs)), dtype=np.int64)
        for k, (dr, dc) in enumerate(dirs):
            col = padded[rr + dr, cc + dc]
            if dr and dc and not corner_cutting:
                # both orthogonal neighbours must be free
                col = np.where((padded[rr + dr, cc] >= 0) & (padded[rr, cc + dc] >= 0), col, -1)
            nbr[:, k] = col
        weights = np.array([SQRT2 if dr and dc else 1.0 for dr, dc in dirs])
        valid = nbr >= 0
        indptr = np.zeros(self.cell_ids.size + 1, dtype=np.int64)
        np.cumsum(valid.sum(axis=1), out=indptr[1:])
        data = np.broadcast_to(weights, nbr.shape)[valid]
        n = self.cell_ids.size
        self.matrix = sparse.csr_matrix((data, nbr[valid], indptr), shape=(n, n))

    def navigation_function(self, goal_cell: tuple[int, int], *, limit: float = np.inf) -> np.ndarray:
        """NF1 from ``goal_cell`` (row, col): (H, W) float64 [cells], inf where unreachable or blocked.

        With a finite ``limit`` [cells] the wave stops there (cells farther are inf), as
        navfn stops its wavefront once the start is reached: the values below it are exact.
        """
        h, w = self.shape
        r, c = int(goal_cell[0]), int(goal_cell[1])
        if not (0 <= r < h and 0 <= c < w):
            raise ValueError(f"goal cell {goal_cell} lies outside the {h}x{w} grid")
        node = self.node_of[r * w + c]
        if node < 0:
            raise ValueError(f"goal cell {goal_cell} is not free")
        return self._field([int(node)], limit)

    def navigation_function_from(self, cells: list[tuple[int, int]], *, limit: float = np.inf) -> np.ndarray:
        """NF1 with several goal cells (the distance to the nearest); blocked or outside cells are ignored.
        Raises ValueError when none is free."""
        h, w = self.shape
        nodes = sorted(
            {int(self.node_of[r * w + c]) for r, c in cells if 0 <= r < h and 0 <= c < w and self.node_of[r * w + c] >= 0}
        )
        if not nodes:
            raise ValueError(f"none of the goal cells {cells} is free")
        return self._field(nodes, limit)

    def _field(self, nodes: list[int], limit: float = np.inf) -> np.ndarray:
        h, w = self.shape
        if not limit >= 0:
            raise ValueError(f"limit {limit} must be >= 0 [cells]")
        if self.connectivity == 4 and len(nodes) == 1:
            dist = self._bfs_levels(nodes[0])  # unit costs: the wave is a breadth-first search
            if limit < np.inf:
                dist[dist > limit] = np.inf
        else:
            dist = csgraph.dijkstra(self.matrix, directed=True, indices=nodes, min_only=True, limit=limit)
        out = np.full(h * w, np.inf)
        out[self.cell_ids] = dist
        return out.reshape(h, w)

    def _bfs_levels(self, root: int) -> np.ndarray:
        """Hop count from ``root`` to every node (inf where unreachable): Latombe's NF1 wave.

        ``breadth_first_order`` (compiled) visits the nodes level by level; every node's parent
        was visited before it, and the parents' positions in the visit order never decrease
        (a FIFO queue). So level k + 1 is the run of nodes whose parents lie in level k, and
        its end is one binary search: one Python step per level, not per node.
        """
        order, pred = csgraph.breadth_first_order(self.matrix, root, directed=True, return_predecessors=True)
        position = np.empty(self.matrix.shape[0], np.int64)
        position[order] = np.arange(order.size)
        parent_pos = position[pred[order[1:]]]  # non-decreasing
        ends = [1]
        while ends[-1] < order.size:
            ends.append(1 + int(parent_pos.searchsorted(ends[-1])))
        sizes = np.diff([0, *ends])
        dist = np.full(self.matrix.shape[0], np.inf)
        dist[order] = np.repeat(np.arange(sizes.size, dtype=np.float64), sizes)
        return dist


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
