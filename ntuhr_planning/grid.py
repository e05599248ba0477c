"""The configuration space.

The configuration space (report, section 1) is the map with every obstacle grown by the
robot's circular planning footprint: one binary dilation by the footprint's disc. For a
circular footprint the robot fits at a pose exactly when its centre lies in a free C-space
cell, whatever its heading, so collision checks reduce to array look-ups. The maps come
from :mod:`ntuhr_common.maps`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ntuhr_common.types import OccupancyMap


# --------------------------------------------------------------------- configuration space
def footprint_kernel(radius_cells: float) -> np.ndarray:
    """(2R+1, 2R+1) uint8 kernel: 1 at offsets (dr, dc) whose cell square lies closer than
    ``radius_cells`` to the centre cell's centre (``hypot(max(|dr| - 1/2, 0), max(|dc| - 1/2, 0))``)."""
    reach = int(math.ceil(radius_cells + 0.5))
    d = np.abs(np.arange(-reach, reach + 1, dtype=np.float64))
    gap = np.maximum(d - 0.5, 0.0)
    return (np.hypot(gap[:, None], gap[None, :]) < radius_cells).astype(np.uint8)


def inflate(blocked: np.ndarray, radius_cells: float) -> np.ndarray:
    """Grow obstacles by a disc of radius ``radius_cells`` [cells].

    A cell is blocked when the disc centred on its centre overlaps an obstacle *cell square*,
    not only an obstacle centre: a one-cell door must not let a wider robot through. This is
    a binary dilation by :func:`footprint_kernel`, exact on the grid, done with OpenCV's
    ``dilate`` (a few ms on a 1000 x 1000 map).

    Parameters
    ----------
    blocked : (H, W) bool array
    radius_cells : float, >= 0 [cells]

    Returns
    -------
    (H, W) bool array, True in the grown obstacles.
    """
    import cv2

    blocked = np.asarray(blocked, dtype=bool)
    if blocked.ndim != 2:
        raise ValueError(f"blocked must be 2-D, got shape {blocked.shape}")
    if not (math.isfinite(radius_cells) and radius_cells >= 0):
        raise ValueError(f"inflation radius {radius_cells} must be finite and >= 0 [cells]")
    if radius_cells == 0 or not blocked.any() or blocked.all():
        return blocked.copy()
    kernel = footprint_kernel(radius_cells)
    grown = cv2.dilate(blocked.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return grown.astype(bool)


SAFE, BLOCKED, MIXED = 0, 1, 2  # cell classes of ConfigurationSpace.cell_class


def _gap_kernel(radius_cells: float, shrink: float) -> np.ndarray:
    """Offsets whose square-to-square gap, with the near square shrunk to a point (shrink 0.5)
    or kept whole (shrink 1.0), is below ``radius_cells``."""
    reach = int(math.ceil(radius_cells + shrink))
    d = np.abs(np.arange(-reach, reach + 1, dtype=np.float64))
    gap = np.maximum(d - shrink, 0.0)
    return (np.hypot(gap[:, None], gap[None, :]) < radius_cells).astype(np.uint8)


@dataclass(frozen=True)
class ConfigurationSpace:
    """A map with its obstacles grown by the robot's circular footprint.

    ``raw_blocked`` is the map's own obstacles (and unknown cells unless ``unknown_is_free``).
    The robot may stand at a point when the footprint disc around it overlaps no obstacle
    square and stays inside the map. Two views of that set:

    * ``blocked`` (H, W) bool: the test at cell *centres* (exact there). It defines the
      NF1 graph and where random samples are drawn;
    * ``cell_class`` (H, W) uint8 for points anywhere: ``SAFE`` (every point of the cell is
      free), ``BLOCKED`` (no point is) or ``MIXED`` (near an obstacle edge: tested exactly
      against the obstacle squares around it). This is what collision checking uses, so a
      one-cell door of a coarse map is passable exactly when the robot fits through it.

    Points outside the map are blocked, and the map's border counts as a wall.
    """

    omap: OccupancyMap
    footprint_radius_m: float = 0.12
    unknown_is_free: bool = False
    occupied_threshold: int = 50
    raw_blocked: np.ndarray = field(init=False, repr=False, compare=False)
    blocked: np.ndarray = field(init=False, repr=False, compare=False)
    cell_class: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        import cv2

        if not (math.isfinite(self.footprint_radius_m) and self.footprint_radius_m >= 0):
            raise ValueError(f"footprint radius {self.footprint_radius_m} m must be finite and >= 0")
        if not 1 <= self.occupied_threshold <= 100:
            raise ValueError(f"occupied threshold {self.occupied_threshold} must lie in 1..100")
        raw = self.omap.blocked(unknown_is_blocked=not self.unknown_is_free, threshold=self.occupied_threshold)
        r = self.footprint_radius_m / self.omap.resolution  # [cells]
        pad = int(math.ceil(r + 1.0)) + 1
        padded = np.pad(raw, pad, constant_values=True)  # outside the map is a wall
        h, w = raw.shape

        def dilate(kernel: np.ndarray) -> np.ndarray:
            if r == 0:
                return raw.copy()
            out = cv2.dilate(padded.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=1)
            return out[pad : pad + h, pad : pad + w].astype(bool)

        centre_blocked = dilate(footprint_kernel(r)) if r > 0 else raw.copy()
        not_safe = dilate(_gap_kernel(r, 1.0)) if r > 0 else raw.copy()
        inner = r - math.sqrt(0.5)  # centre clearance below this: every point of the cell is blocked
        all_blocked = (dilate(footprint_kernel(inner)) if inner > 0 else raw.copy()) | raw
        cls = np.full(raw.shape, MIXED, dtype=np.uint8)
        cls[~not_safe] = SAFE
        cls[all_blocked] = BLOCKED
        object.__setattr__(self, "raw_blocked", raw)
        object.__setattr__(self, "blocked", centre_blocked)
        object.__setattr__(self, "cell_class", cls)
        object.__setattr__(self, "_padded", padded)
        object.__setattr__(self, "_pad", pad)
        # offsets (dr, dc) whose obstacle square may come within r of a point of a cell
        k = _gap_kernel(r, 1.0) if r > 0 else np.ones((1, 1), np.uint8)
        kr = k.shape[0] // 2
        offs = np.argwhere(k) - kr
        object.__setattr__(self, "_offsets", offs)

    @property
    def resolution(self) -> float:
        return self.omap.resolution

    @property
    def shape(self) -> tuple[int, int]:
        return self.blocked.shape  # type: ignore[return-value]

    @property
    def free(self) -> np.ndarray:
        """(H, W) bool: cells whose centre is free (the NF1 graph's nodes)."""
        return ~self.blocked

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) int arrays of the cells holding world points ``xy`` ((..., 2) [m]); may be outside."""
        xy = np.asarray(xy, dtype=np.float64)
        res = self.omap.resolution
        cols = np.floor((xy[..., 0] - self.omap.origin_x) / res).astype(np.int64)
        rows = np.floor((xy[..., 1] - self.omap.origin_y) / res).astype(np.int64)
        return rows, cols

    def points_free(self, xy: np.ndarray, *, raw: bool = False) -> np.ndarray:
        """Bool array (xy.shape[:-1]): True where the footprint at world point ``xy`` is collision-free
        (exact; with ``raw=True``: where the point itself lies in a free map cell)."""
        xy = np.asarray(xy, dtype=np.float64)
        rows, cols = self.cells(xy)
        h, w = self.shape
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        out = np.zeros(rows.shape, dtype=bool)
        if raw:
            out[inside] = ~self.raw_blocked[rows[inside], cols[inside]]
            return out
        cls = np.full(rows.shape, BLOCKED, dtype=np.uint8)
        cls[inside] = self.cell_class[rows[inside], cols[inside]]
        out[cls == SAFE] = True
        mixed = cls == MIXED
        if mixed.any():
            out[mixed] = self._exact_free(xy[mixed], rows[mixed], cols[mixed])
        return out

    def _exact_free(self, xy: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Exact disc-versus-obstacle-squares test for (N, 2) points in MIXED cells."""
        res = self.omap.resolution
        offs = self._offsets  # type: ignore[attr-defined]
        pad = self._pad  # type: ignore[attr-defined]
        rr = rows[:, None] + offs[None, :, 0]  # (N, K) obstacle candidate cells
        cc = cols[:, None] + offs[None, :, 1]
        occ = self._padded[rr + pad, cc + pad]  # type: ignore[attr-defined]
        x0 = self.omap.origin_x + cc * res
        y0 = self.omap.origin_y + rr * res
        dx = np.maximum(np.maximum(x0 - xy[:, 0:1], xy[:, 0:1] - (x0 + res)), 0.0)
        dy = np.maximum(np.maximum(y0 - xy[:, 1:2], xy[:, 1:2] - (y0 + res)), 0.0)
        hit = occ & (dx * dx + dy * dy < self.footprint_radius_m**2)
        return ~hit.any(axis=1)

    def point_checker(self):
        """A fast scalar test ``free(x, y) -> bool`` (the same as :meth:`points_free`), for
        Python inner loops and OMPL callbacks; it caches the obstacle squares near each MIXED cell."""
        h, w = self.shape
        cls = np.ascontiguousarray(self.cell_class).tobytes()
        ox, oy, res = self.omap.origin_x, self.omap.origin_y, self.omap.resolution
        inv = 1.0 / res
        r2 = self.footprint_radius_m**2
        boxes: dict[int, tuple[tuple[float, float, float, float], ...]] = {}
        offs = self._offsets  # type: ignore[attr-defined]
        pad = self._pad  # type: ignore[attr-defined]
        padded = self._padded  # type: ignore[attr-defined]
        floor = math.floor

        def near_boxes(row: int, col: int) -> tuple[tuple[float, float, float, float], ...]:
            rr = row + offs[:, 0]
            cc = col + offs[:, 1]
            occ = padded[rr + pad, cc + pad]
            return tuple(
                (ox + c * res, oy + r * res, ox + (c + 1) * res, oy + (r + 1) * res)
                for r, c in zip(rr[occ].tolist(), cc[occ].tolist(), strict=True)
            )

        def free(x: float, y: float) -> bool:
            col = floor((x - ox) * inv)
            row = floor((y - oy) * inv)
            if row < 0 or row >= h or col < 0 or col >= w:
                return False
            i = row * w + col
            c = cls[i]
            if c == 0:
                return True
            if c == 1:
                return False
            b = boxes.get(i)
            if b is None:
                b = boxes[i] = near_boxes(row, col)
            for x0, y0, x1, y1 in b:
                dx = x0 - x if x < x0 else (x - x1 if x > x1 else 0.0)
                dy = y0 - y if y < y0 else (y - y1 if y > y1 else 0.0)
                if dx * dx + dy * dy < r2:
                    return False
            return True

        return free

    def point_free(self, x: float, y: float) -> bool:
        return bool(self.points_free(np.array([x, y]))[()])

    def segment_free(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """True when the footprint swept along the straight segment a-b stays free (sampled at 1/3 cell)."""
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        n = max(2, int(math.ceil(length / (self.resolution / 3.0))) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts = np.asarray(a)[None, :] * (1 - t) + np.asarray(b)[None, :] * t
        return bool(self.points_free(pts).all())
