"""Maps and the configuration space.

Loaders for the two map formats the planners read, both returned as
:class:`ntuhr_common.types.OccupancyMap` (row 0 at the bottom, y up, ROS semantics):

* ROS ``map_server`` YAML + image (PGM read natively; other image types through OpenCV),
  ``trinary`` / ``scale`` / ``raw`` modes, ``negate``, thresholds, origin;
* Moving AI ``.map`` (Sturtevant 2012): no scale, so a resolution [m/cell] is passed in;
  the file's row 0 is the top, so rows are flipped; and ``.scen`` scenario files.

The configuration space (report, section 1) is the map with every obstacle grown by the
robot's circular planning footprint: one binary dilation by the footprint's disc. For a
circular footprint the robot fits at a pose exactly when its centre lies in a free C-space
cell, whatever its heading, so collision checks reduce to array look-ups.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ntuhr_common.types import OccupancyMap

from .errors import MapError

MOVINGAI_PASSABLE = frozenset(".GS")
MOVINGAI_BLOCKED = frozenset("@OTW")
DEFAULT_RESOLUTION_M = 0.05


# --------------------------------------------------------------------------- loaders
def load_map(path: str | Path, *, resolution: float | None = None) -> OccupancyMap:
    """Load a ROS map (``.yaml``) or a Moving AI map (``.map``) by its extension.

    ``resolution`` [m/cell] is required meaning only for Moving AI maps (default 0.05);
    for a ROS map it must be None or equal to the YAML's value.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        omap = load_ros_map(path)
        if resolution is not None and not math.isclose(resolution, omap.resolution):
            raise MapError(
                f"--resolution {resolution} contradicts {path.name}'s resolution {omap.resolution}"
            )
        return omap
    if suffix == ".map":
        return load_movingai_map(path, resolution=DEFAULT_RESOLUTION_M if resolution is None else resolution)
    raise MapError(f"{path}: unknown map format {suffix!r} (expected .yaml or .map)")


def read_pgm(path: str | Path) -> np.ndarray:
    """Read a binary (P5) or ASCII (P2) PGM as an (H, W) uint8/uint16 array, row 0 = top."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MapError(f"cannot read {path}: {exc.strerror}") from None
    # Header tokens: magic, width, height, maxval, separated by whitespace and # comments.
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        m = re.compile(rb"\s*(#[^\n]*\n\s*)*([^\s#]+)").match(raw, pos)
        if m is None:
            raise MapError(f"{path.name}: truncated PGM header")
        tokens.append(m.group(2))
        pos = m.end()
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise MapError(f"{path.name}: not a PGM file (magic {magic!r})")
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise MapError(f"{path.name}: bad PGM header {tokens!r}") from None
    if width <= 0 or height <= 0 or not 0 < maxval < 65536:
        raise MapError(f"{path.name}: bad PGM size {width}x{height} or maxval {maxval}")
    if magic == b"P5":
        dtype = np.dtype(np.uint8) if maxval < 256 else np.dtype(">u2")
        body = raw[pos + 1 :]  # exactly one whitespace byte after maxval
        need = width * height * dtype.itemsize
        if len(body) < need:
            raise MapError(f"{path.name}: PGM body has {len(body)} bytes, {need} expected for {width}x{height}")
        img = np.frombuffer(body[:need], dtype=dtype).reshape(height, width)
    else:
        values = np.array(raw[pos:].split(), dtype=np.int64)
        if values.size < width * height:
            raise MapError(f"{path.name}: ASCII PGM has {values.size} values, {width * height} expected")
        img = values[: width * height].reshape(height, width)
    if maxval != 255:  # map_server scales to 0..255
        img = np.round(img.astype(np.float64) * (255.0 / maxval))
    return np.asarray(img, dtype=np.uint8)


def load_ros_map(yaml_path: str | Path) -> OccupancyMap:
    """Load a ROS ``map_server`` map (YAML + image), following map_server's rules.

    Returns an OccupancyMap with -1 unknown, 0 free, 100 occupied (``trinary``), a 0..100
    scale (``scale``) or the raw values (``raw``); image rows are flipped so row 0 is the bottom.
    """
    yaml_path = Path(yaml_path)
    try:
        meta = yaml.safe_load(yaml_path.read_text())
    except OSError as exc:
        raise MapError(f"cannot read {yaml_path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise MapError(f"{yaml_path.name}: not valid YAML ({exc.__class__.__name__})") from None
    if not isinstance(meta, dict):
        raise MapError(f"{yaml_path.name}: expected a mapping of map metadata")
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise MapError(f"{yaml_path.name}: missing required key {key!r}")
    try:
        resolution = float(meta["resolution"])
        origin = [float(v) for v in meta["origin"]]
        negate = int(meta.get("negate", 0))
        occ_t = float(meta.get("occupied_thresh", 0.65))
        free_t = float(meta.get("free_thresh", 0.196))
    except (TypeError, ValueError):
        raise MapError(f"{yaml_path.name}: resolution, origin, negate and thresholds must be numbers") from None
    mode = str(meta.get("mode", "trinary"))
    if len(origin) != 3:
        raise MapError(f"{yaml_path.name}: origin must be [x, y, yaw], got {meta['origin']!r}")
    if not (math.isfinite(resolution) and resolution > 0):
        raise MapError(f"{yaml_path.name}: resolution {resolution} must be positive")
    if not 0.0 <= free_t < occ_t <= 1.0:
        raise MapError(f"{yaml_path.name}: need 0 <= free_thresh ({free_t}) < occupied_thresh ({occ_t}) <= 1")
    if mode not in ("trinary", "scale", "raw"):
        raise MapError(f"{yaml_path.name}: unknown mode {mode!r} (trinary, scale or raw)")
    image_path = Path(str(meta["image"]))
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path
    if not image_path.exists():
        raise MapError(f"{yaml_path.name}: image {image_path} does not exist")
    if image_path.suffix.lower() == ".pgm":
        img = read_pgm(image_path)
    else:
        import cv2

        img = cv2.imread(str(image_path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise MapError(f"{yaml_path.name}: cannot decode image {image_path.name}")
        if img.ndim == 3:  # map_server averages the colour channels (alpha ignored)
            img = img[..., :3].mean(axis=2)
    img = np.flipud(np.asarray(img, dtype=np.float64))  # row 0 = bottom of the map
    if mode == "raw":
        data = np.clip(img, -1, 100)
        data = np.where(img > 100, -1, data)
    else:
        occ = img / 255.0 if negate else (255.0 - img) / 255.0
        data = np.full(img.shape, -1.0)
        data[occ > occ_t] = 100
        data[occ < free_t] = 0
        if mode == "scale":
            mid = (occ >= free_t) & (occ <= occ_t)
            data[mid] = np.round(99.0 * (occ[mid] - free_t) / (occ_t - free_t))
    return OccupancyMap(
        data=data.astype(np.int8),
        resolution=resolution,
        origin_x=origin[0],
        origin_y=origin[1],
        origin_yaw=origin[2],
    )


def load_movingai_map(path: str | Path, *, resolution: float = DEFAULT_RESOLUTION_M) -> OccupancyMap:
    """Load a Moving AI ``.map`` grid; ``resolution`` [m/cell] sets its scale, origin (0, 0)."""
    path = Path(path)
    if not (math.isfinite(resolution) and resolution > 0):
        raise MapError(f"resolution {resolution} must be a positive number [m/cell]")
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise MapError(f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise MapError(f"{path.name}: not a text file") from None
    header: dict[str, str] = {}
    i = 0
    while i < len(lines) and lines[i].strip().lower() != "map":
        parts = lines[i].split()
        if len(parts) == 2:
            header[parts[0].lower()] = parts[1]
        elif parts:
            raise MapError(f"{path.name}:{i + 1}: bad header line {lines[i]!r} (expected 'key value' or 'map')")
        i += 1
    if i == len(lines):
        raise MapError(f"{path.name}: no 'map' line; not a Moving AI map")
    try:
        height, width = int(header["height"]), int(header["width"])
    except (KeyError, ValueError):
        raise MapError(f"{path.name}: header needs integer 'height' and 'width'") from None
    rows = [r.rstrip("\r") for r in lines[i + 1 : i + 1 + height]]
    if len(rows) != height or height <= 0 or width <= 0:
        raise MapError(f"{path.name}: expected {height} rows of the map, found {len(rows)}")
    bad = [(n, len(r)) for n, r in enumerate(rows) if len(r) != width]
    if bad:
        raise MapError(f"{path.name}: map row {bad[0][0]} has {bad[0][1]} characters, {width} expected")
    chars = np.frombuffer("".join(rows).encode("ascii", "replace"), dtype=np.uint8).reshape(height, width)
    passable = np.isin(chars, np.frombuffer("".join(sorted(MOVINGAI_PASSABLE)).encode(), np.uint8))
    blocked = np.isin(chars, np.frombuffer("".join(sorted(MOVINGAI_BLOCKED)).encode(), np.uint8))
    unknown = ~(passable | blocked)
    if unknown.any():
        r, c = np.argwhere(unknown)[0]
        raise MapError(f"{path.name}: unknown terrain {chr(chars[r, c])!r} at row {r}, column {c}")
    data = np.where(blocked, 100, 0).astype(np.int8)
    return OccupancyMap(data=np.flipud(data).copy(), resolution=float(resolution))


@dataclass(frozen=True)
class Scenario:
    """One Moving AI query: start/goal in the file's cell coordinates (x = column, y = row from the top)."""

    bucket: int
    map_name: str
    width: int
    height: int
    start_xy: tuple[int, int]
    goal_xy: tuple[int, int]
    optimal_length: float  # [cells], octile, no corner cutting

    def start_world(self, omap: OccupancyMap) -> tuple[float, float]:
        return movingai_cell_to_world(omap, *self.start_xy)

    def goal_world(self, omap: OccupancyMap) -> tuple[float, float]:
        return movingai_cell_to_world(omap, *self.goal_xy)


def movingai_cell_to_world(omap: OccupancyMap, x: int, y: int) -> tuple[float, float]:
    """World centre [m] of Moving AI cell (x = column, y = row counted from the top)."""
    return omap.cell_to_world(omap.height - 1 - int(y), int(x))


def load_scenarios(path: str | Path) -> list[Scenario]:
    """Parse a Moving AI ``.scen`` file (``version 1``, tab-separated queries)."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise MapError(f"cannot read {path}: {exc.strerror}") from None
    if not lines or not lines[0].lower().startswith("version"):
        raise MapError(f"{path.name}: a .scen file starts with 'version 1'")
    out: list[Scenario] = []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        parts = line.split("\t") if "\t" in line else line.split()
        if len(parts) != 9:
            raise MapError(f"{path.name}:{n}: expected 9 fields, found {len(parts)}")
        try:
            out.append(
                Scenario(
                    bucket=int(parts[0]),
                    map_name=parts[1],
                    width=int(parts[2]),
                    height=int(parts[3]),
                    start_xy=(int(parts[4]), int(parts[5])),
                    goal_xy=(int(parts[6]), int(parts[7])),
                    optimal_length=float(parts[8]),
                )
            )
        except ValueError:
            raise MapError(f"{path.name}:{n}: non-numeric field in {line!r}") from None
    return out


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
