"""Occupancy map files: read and write them as :class:`ntuhr_common.types.OccupancyMap`.

Every map is returned with row 0 at the bottom (y up, ``nav_msgs/OccupancyGrid`` semantics):

* ROS ``map_server`` YAML + image (PGM read natively; other image types through OpenCV),
  ``trinary`` / ``scale`` / ``raw`` modes, ``negate``, thresholds, origin; written back by
  :func:`save_ros_map` as ``map_saver`` does (trinary PGM: 0 occupied, 254 free, 205 unknown);
* Moving AI ``.map`` (Sturtevant 2012): no scale, so a resolution [m/cell] is passed in;
  the file's row 0 is the top, so rows are flipped; and ``.scen`` scenario files.

The planner, the simulation and the tools all read maps here, so none imports another's
package to open a file. A file that cannot be read raises :class:`~ntuhr_common.errors.MapError`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ntuhr_common.errors import MapError
from ntuhr_common.types import OccupancyMap

MOVINGAI_PASSABLE = frozenset(".GS")
MOVINGAI_BLOCKED = frozenset("@OTW")
DEFAULT_RESOLUTION_M = 0.05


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


# ----------------------------------------------------------------------------- writers
def write_pgm(path: str | Path, img: np.ndarray) -> None:
    """Write an (H, W) uint8 array as a binary (P5) PGM, row 0 = top of the picture."""
    img = np.asarray(img)
    if img.ndim != 2 or img.size == 0 or img.dtype != np.uint8:
        raise MapError(f"a PGM image must be a non-empty (H, W) uint8 array, got {img.dtype} {img.shape}")
    h, w = img.shape
    Path(path).write_bytes(f"P5\n{w} {h}\n255\n".encode() + np.ascontiguousarray(img).tobytes())


def save_ros_map(omap: OccupancyMap, yaml_path: str | Path, *, threshold: int = 50) -> Path:
    """Write ``omap`` as a ``map_saver`` trinary map: ``<name>.yaml`` beside ``<name>.pgm``.

    Cells >= ``threshold`` are written occupied (0), free cells 254, unknown (-1) 205, the
    values :func:`load_ros_map` reads back to 100, 0 and -1. Returns the image's path.
    """
    yaml_path = Path(yaml_path)
    if yaml_path.suffix.lower() not in (".yaml", ".yml"):
        raise MapError(f"{yaml_path}: a ROS map is saved as a .yaml file (beside its .pgm)")
    data = omap.data
    img = np.full(data.shape, 254, dtype=np.uint8)
    img[data < 0] = 205
    img[data >= threshold] = 0
    image_path = yaml_path.with_suffix(".pgm")
    write_pgm(image_path, img[::-1])  # row 0 of the map is its bottom, of the picture its top
    meta = {"image": image_path.name, "mode": "trinary", "resolution": float(omap.resolution),
            "origin": [float(omap.origin_x), float(omap.origin_y), float(omap.origin_yaw)],
            "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None))
    return image_path
