"""The simulated world: a textured floor, obstacles from an occupancy map, face billboards.

A world file is a ROS map YAML (+ PGM); its optional ``faces:`` list places face billboards
(:func:`read_world_faces`).

Two layers:

* pure numpy (testable without a physics engine): :func:`procedural_texture` (a periodic
  1/f colour noise, so tiled surfaces have no seams and stereo matching finds texture at
  every scale it looks at), :func:`merge_cells` (occupied cells of a map merged into few
  axis-aligned rectangles that cover exactly those cells), :func:`map_boxes` (those
  rectangles as world boxes), :func:`box_mesh` / :func:`billboard_mesh` (triangle meshes
  whose UVs tile a texture at a fixed size in metres instead of stretching it over a face);
* :class:`WorldBuilder`, which puts them into one PyBullet client (``pybullet`` is imported
  lazily by the caller that passes the module in; this module never connects on its own).

Conventions: world frame = the map frame (REP 103, z up, floor at z = 0); an
:class:`~ntuhr_common.types.OccupancyMap` has row 0 at the bottom (y up).
TinyRenderer samples textures with wrap-around and without mip-mapping: textures are
low-passed so that a texel pattern never falls below ~3 px at the distances the head cameras
see (0.3-3 m), which keeps the left and right images consistent.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ntuhr_common.geometry import yaw_to_quaternion
from ntuhr_common.types import OccupancyMap
from ntuhr_description.errors import SimulationError


# --------------------------------------------------------------------------------------
# textures
# --------------------------------------------------------------------------------------
def procedural_texture(rng: np.random.Generator, size: int = 256, *, beta: float = 1.0,
                       cutoff: float = 0.5, contrast: float = 1.0,
                       tint: tuple[float, float, float] | None = None) -> np.ndarray:
    """A seamless (periodic) colour noise texture, (size, size, 3) uint8 RGB.

    Parameters
    ----------
    rng : randomness (pass a seeded generator for a repeatable world).
    size : side [px], a power of two is best.
    beta : spectral slope, amplitude ~ 1 / f**beta (1-2: natural, blotchy at many scales).
    cutoff : highest spatial frequency kept, as a fraction of Nyquist (anti-aliasing).
    contrast : 0..1 scale of the deviation from mid grey.
    tint : optional RGB weights (0..1) applied to the result.
    """
    if size < 8 or size > 4096:
        raise ValueError(f"texture size {size} must lie in 8..4096 px")
    if not (0 < cutoff <= 1) or not (0 < contrast <= 1):
        raise ValueError(f"cutoff {cutoff} and contrast {contrast} must lie in (0, 1]")
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.rfftfreq(size)[None, :]
    f = np.hypot(fx, fy)
    amp = np.zeros_like(f)
    keep = (f > 0) & (f <= 0.5 * cutoff)
    amp[keep] = f[keep] ** (-beta)
    out = np.empty((size, size, 3))
    # a shared luminance field plus weaker per-channel fields: colour variety without
    # losing the luminance texture the matchers use.
    lum = _noise(rng, amp, size)
    for c in range(3):
        out[..., c] = lum + 0.5 * _noise(rng, amp, size)
    out -= out.mean()
    out /= max(2.5 * float(out.std()), 1e-12)  # +-2.5 sigma fills the range (a few clip)
    img = 127.5 + 127.0 * contrast * out
    if tint is not None:
        img = img * np.asarray(tint, dtype=float)[None, None, :]
    return np.clip(img, 0, 255).astype(np.uint8)


def _noise(rng: np.random.Generator, amp: np.ndarray, size: int) -> np.ndarray:
    phase = rng.uniform(0, 2 * np.pi, amp.shape)
    spec = amp * rng.rayleigh(1.0, amp.shape) * np.exp(1j * phase)
    return np.fft.irfft2(spec, s=(size, size))


def checker_texture(size: int = 256, squares: int = 8,
                    colors: tuple[tuple[int, int, int], tuple[int, int, int]] = (
                        (200, 200, 200), (90, 90, 90))) -> np.ndarray:
    """A checkerboard, (size, size, 3) uint8: handy for calibration-like scenes."""
    idx = (np.arange(size) * squares // size)
    mask = (idx[:, None] + idx[None, :]) % 2 == 0
    out = np.empty((size, size, 3), np.uint8)
    out[mask] = colors[0]
    out[~mask] = colors[1]
    return out


# --------------------------------------------------------------------------------------
# occupancy map -> boxes
# --------------------------------------------------------------------------------------
def merge_cells(mask: np.ndarray, max_cells: int | None = None) -> list[tuple[int, int, int, int]]:
    """Rectangles ``(row0, col0, row1, col1)`` (half-open) covering exactly the True cells.

    Runs of True cells in each row are merged downwards with identical runs of the next
    rows; a rectangle longer than ``max_cells`` on a side is split. The rectangles do not
    overlap, and their union is the mask.
    """
    m = np.asarray(mask, dtype=bool)
    if m.ndim != 2:
        raise ValueError(f"mask must be 2-D, got shape {m.shape}")
    if max_cells is not None and max_cells < 1:
        raise ValueError(f"max_cells {max_cells} must be >= 1")
    rects: list[tuple[int, int, int, int]] = []
    open_runs: dict[tuple[int, int], int] = {}  # (col0, col1) -> row0
    H, W = m.shape
    for r in range(H + 1):
        runs: set[tuple[int, int]] = set()
        if r < H:
            row = np.concatenate(([False], m[r], [False]))
            d = np.flatnonzero(np.diff(row.astype(np.int8)))
            runs = {(int(a), int(b)) for a, b in zip(d[::2], d[1::2], strict=True)}
        for run in list(open_runs):
            if run not in runs or (max_cells is not None and r - open_runs[run] >= max_cells):
                rects.append((open_runs.pop(run), run[0], r, run[1]))
        for run in runs:
            open_runs.setdefault(run, r)
    if max_cells is not None:
        split = []
        for r0, c0, r1, c1 in rects:
            for cs in range(c0, c1, max_cells):
                split.append((r0, cs, r1, min(cs + max_cells, c1)))
        rects = split
    return sorted(rects)


@dataclass(frozen=True)
class Box:
    """An axis-aligned (in its own yaw) box: centre (3,) [m], full size (3,) [m], yaw [rad]."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0


@dataclass(frozen=True)
class WorldConfig:
    """How a map becomes a world.

    obstacle_height_m : height of every obstacle box [m].
    occupied_threshold : cells with value >= this are obstacles (0..100).
    unknown_as_obstacle : also build boxes on unknown (-1) cells.
    max_box_m : longest side of one box (long walls are split so the texture scale and the
        contact pairs stay sensible) [m].
    region : optional (xmin, ymin, xmax, ymax) [m]: only cells inside it become boxes
        (big SLAM maps otherwise give thousands of bodies).
    texture_tile_m : one texture repeat on obstacle faces [m].
    floor_tile_m : one texture repeat on the floor [m].
    floor_margin_m : floor extent beyond the map on each side [m].
    n_textures : distinct obstacle textures drawn from the rng.
    chunk_m : side of the square map tiles whose boxes share one static body [m].
    texture_px : texture side [px].
    """

    obstacle_height_m: float = 0.5
    occupied_threshold: int = 50
    unknown_as_obstacle: bool = False
    max_box_m: float = 1.0
    region: tuple[float, float, float, float] | None = None
    texture_tile_m: float = 0.8
    floor_tile_m: float = 1.0
    floor_margin_m: float = 5.0
    n_textures: int = 4
    texture_px: int = 256
    chunk_m: float = 8.0

    def __post_init__(self) -> None:
        for name in ("obstacle_height_m", "max_box_m", "texture_tile_m", "floor_tile_m",
                     "chunk_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v} must be a positive number")
        if not (0 <= self.occupied_threshold <= 100):
            raise ValueError(f"occupied_threshold {self.occupied_threshold} must lie in 0..100")
        if not (math.isfinite(self.floor_margin_m) and self.floor_margin_m >= 0):
            raise ValueError(f"floor_margin_m {self.floor_margin_m} must be >= 0")
        if self.n_textures < 1 or not (8 <= self.texture_px <= 2048):
            raise ValueError("n_textures must be >= 1 and texture_px in 8..2048")
        if self.region is not None:
            x0, y0, x1, y1 = self.region
            if not (x0 < x1 and y0 < y1):
                raise ValueError(f"region {self.region} must be (xmin, ymin, xmax, ymax)")


def map_boxes(omap: OccupancyMap, config: WorldConfig = WorldConfig()) -> list[Box]:
    """The obstacle boxes of ``omap``: occupied cells merged into rectangles, in the map frame."""
    mask = omap.data >= config.occupied_threshold
    if config.unknown_as_obstacle:
        mask |= omap.data < 0
    res = omap.resolution
    if config.region is not None:
        x0, y0, x1, y1 = config.region
        cols = omap.origin_x + (np.arange(omap.width) + 0.5) * res
        rows = omap.origin_y + (np.arange(omap.height) + 0.5) * res
        inside = ((rows >= y0) & (rows <= y1))[:, None] & ((cols >= x0) & (cols <= x1))[None, :]
        mask &= inside
    max_cells = max(1, int(config.max_box_m / res + 1e-9))
    c, s = math.cos(omap.origin_yaw), math.sin(omap.origin_yaw)
    h = config.obstacle_height_m
    boxes = []
    for r0, c0, r1, c1 in merge_cells(mask, max_cells):
        lx, ly = (c0 + c1) / 2 * res, (r0 + r1) / 2 * res  # centre in the map's own axes
        boxes.append(Box(
            (omap.origin_x + c * lx - s * ly, omap.origin_y + s * lx + c * ly, h / 2),
            ((c1 - c0) * res, (r1 - r0) * res, h),
            omap.origin_yaw,
        ))
    return boxes


# --------------------------------------------------------------------------------------
# meshes with metric UVs
# --------------------------------------------------------------------------------------
@dataclass
class Mesh:
    vertices: list[list[float]] = field(default_factory=list)
    normals: list[list[float]] = field(default_factory=list)
    uvs: list[list[float]] = field(default_factory=list)
    indices: list[int] = field(default_factory=list)

    def quad(self, center, u_dir, v_dir, half_u: float, half_v: float,
             uv0=(0.0, 0.0), uv1=(1.0, 1.0)) -> None:
        """A rectangle seen from the side ``u_dir x v_dir`` points to, u right, v up."""
        c = np.asarray(center, dtype=float)
        u = np.asarray(u_dir, dtype=float) * half_u
        v = np.asarray(v_dir, dtype=float) * half_v
        n = np.cross(u_dir, v_dir)
        base = len(self.vertices)
        for du, dv, (tu, tv) in ((-1, -1, (uv0[0], uv0[1])), (1, -1, (uv1[0], uv0[1])),
                                 (1, 1, (uv1[0], uv1[1])), (-1, 1, (uv0[0], uv1[1]))):
            self.vertices.append((c + du * u + dv * v).tolist())
            self.normals.append(n.tolist())
            self.uvs.append([float(tu), float(tv)])
        self.indices += [base, base + 1, base + 2, base, base + 2, base + 3]


_FACES = (  # normal, u (right), v (up) as seen from outside
    ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    ((-1, 0, 0), (0, -1, 0), (0, 0, 1)),
    ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
    ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
    ((0, 0, -1), (-1, 0, 0), (0, 1, 0)),
)


_FN, _FU, _FV = (np.array([f[k] for f in _FACES], dtype=float) for k in range(3))  # (6, 3) each
_CORNERS = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)  # (du, dv) per vertex
_QUAD_TRIS = np.array([0, 1, 2, 0, 2, 3])


def box_mesh_arrays(sizes: np.ndarray, tile_m: float, offsets: np.ndarray | None = None,
                    centers: np.ndarray | None = None, yaws: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Meshes of N boxes at once: vertices (N*24, 3), normals (N*24, 3), uvs (N*24, 2),
    indices (N*36,). Box k has full size ``sizes[k]`` [m], is turned by ``yaws[k]`` about z
    and centred at ``centers[k]``; its faces tile a texture every ``tile_m`` metres, shifted
    by ``offsets[k]`` (texture repeats)."""
    sz = np.atleast_2d(np.asarray(sizes, dtype=float))
    n = len(sz)
    half = sz / 2  # (N, 3)
    hu = half @ np.abs(_FU).T  # (N, 6) half extent of each face along its u
    hv = half @ np.abs(_FV).T
    hn = half @ np.abs(_FN).T
    du, dv = _CORNERS[:, 0], _CORNERS[:, 1]  # (4,)
    # (N, 6, 4, 3): face centre + du * u * hu + dv * v * hv
    verts = (hn[:, :, None, None] * _FN[None, :, None, :]
             + (du[None, None, :, None] * hu[:, :, None, None]) * _FU[None, :, None, :]
             + (dv[None, None, :, None] * hv[:, :, None, None]) * _FV[None, :, None, :])
    normals = np.broadcast_to(_FN[None, :, None, :], verts.shape)
    off = np.zeros((n, 2)) if offsets is None else np.asarray(offsets, dtype=float).reshape(n, 2)
    uv = np.empty((n, 6, 4, 2))
    uv[..., 0] = off[:, None, None, 0] + ((du + 1) / 2)[None, None, :] * (2 * hu / tile_m)[:, :, None]
    uv[..., 1] = off[:, None, None, 1] + ((dv + 1) / 2)[None, None, :] * (2 * hv / tile_m)[:, :, None]
    verts = verts.reshape(n, 24, 3)
    normals = normals.reshape(n, 24, 3)
    if yaws is not None:
        c, s = np.cos(yaws), np.sin(yaws)
        R = np.zeros((n, 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
        verts = np.einsum("nij,nvj->nvi", R, verts)
        normals = np.einsum("nij,nvj->nvi", R, normals)
    if centers is not None:
        verts = verts + np.asarray(centers, dtype=float).reshape(n, 1, 3)
    quads = (np.arange(n * 6)[:, None] * 4 + _QUAD_TRIS[None, :]).ravel()
    return verts.reshape(-1, 3), normals.reshape(-1, 3), uv.reshape(-1, 2), quads


def box_mesh(size: tuple[float, float, float], tile_m: float,
             offset: tuple[float, float] = (0.0, 0.0)) -> Mesh:
    """A box (full ``size`` [m], centred at the origin) whose faces tile a texture every
    ``tile_m`` metres (``offset`` shifts the UVs, so neighbouring boxes differ)."""
    v, nrm, uv, idx = box_mesh_arrays(np.asarray(size, dtype=float)[None], tile_m,
                                      np.asarray(offset, dtype=float)[None])
    return Mesh(v.tolist(), nrm.tolist(), uv.tolist(), idx.tolist())


def floor_mesh(size: tuple[float, float], tile_m: float) -> Mesh:
    """The floor's visual: the top face (z = 0) of a ``size`` [m] slab centred at the origin,
    the texture tiled every ``tile_m`` metres.

    Only the top face: the head cameras never see below the floor, and TinyRenderer shades
    every pixel a triangle covers before the depth test, so the bottom face of a slab
    (the whole image again) cost ~15 % of each picture for nothing; the images are the same
    pixel for pixel (tests/unit/description/test_render_cost.py)."""
    sx, sy = (float(v) for v in size)
    slab = box_mesh((sx, sy, 0.02), tile_m)
    k = 4 * 4  # _FACES[4] is the +z face: its 4 vertices, UVs as on the slab
    return Mesh([[x, y, 0.0] for x, y, _ in slab.vertices[k:k + 4]], slab.normals[k:k + 4],
                slab.uvs[k:k + 4], [0, 1, 2, 0, 2, 3])


def billboard_mesh(width_m: float, height_m: float, thickness_m: float = 0.01) -> Mesh:
    """A thin panel facing +x: the whole texture on the +x face, upright for a viewer
    looking along -x; the other faces take the texture's centre colour."""
    hx, hy, hz = thickness_m / 2, width_m / 2, height_m / 2
    mesh = Mesh()
    # a viewer at +x looking towards -x has +y on their right and +z up; TinyRenderer
    # samples v = 0 at the image's last row, so the image appears upright
    mesh.quad((hx, 0, 0), (0, 1, 0), (0, 0, 1), hy, hz, (0.0, 0.0), (1.0, 1.0))
    mid = (0.5, 0.5)
    half = np.array([hx, hy, hz])
    for n, u, v in _FACES[1:]:
        n_, u_, v_ = (np.asarray(a, dtype=float) for a in (n, u, v))
        mesh.quad(n_ * float(np.abs(n_) @ half), u_, v_, float(np.abs(u_) @ half),
                  float(np.abs(v_) @ half), mid, mid)
    return mesh


@dataclass(frozen=True)
class FaceBillboard:
    """A photo on a thin upright panel, as a world file's ``faces:`` list places it.

    image : the image file; ``data://...`` names a file of the shared data (``$NTUHR_DATA``),
        resolved by whoever builds the world (the data may be absent).
    x, y, z : the panel's centre in the map [m].
    yaw : the direction the photo faces [rad] (a viewer standing along it sees it upright).
    width_m : panel width [m]; its height follows the image's aspect ratio.
    name : who the photo shows ('' = not said): the truth a test or a plot compares the
        faces node's answer with; the simulation does not use it.
    """

    image: str
    x: float
    y: float
    z: float
    yaw: float
    width_m: float
    name: str = ""

    def __post_init__(self) -> None:
        if not self.image:
            raise ValueError("a face billboard needs an image")
        for name in ("x", "y", "z", "yaw", "width_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"face billboard {self.image}: {name} {getattr(self, name)} must be finite")
        if not (0.0 < self.width_m <= 5.0):
            raise ValueError(f"face billboard {self.image}: width_m {self.width_m} must lie in (0, 5] m")


_FACE_KEYS = ("image", "x", "y", "z", "yaw", "width_m")
_FACE_OPTIONAL = ("name",)


def read_world_faces(world_file: str | Path) -> tuple[FaceBillboard, ...]:
    """The face billboards of a world file: the optional ``faces:`` list of a ROS map YAML.

    Each entry is a mapping with the keys ``image, x, y, z, yaw, width_m`` and optionally
    ``name`` (see :class:`FaceBillboard`); a relative ``image`` is relative to the world file, as the
    map's own ``image:`` is. Other map formats (Moving AI ``.map``) hold no faces: ``()``.
    map_server and :func:`ntuhr_common.maps.load_map` ignore the key.

    Raises ValueError naming the entry and key for a malformed list.
    """
    import yaml  # lazy: only the simulation reads world files

    path = Path(world_file)
    if path.suffix.lower() not in (".yaml", ".yml"):
        return ()
    try:
        meta = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"world file {path} cannot be read: {exc}") from None
    faces = meta.get("faces") if isinstance(meta, dict) else None
    if faces is None:
        return ()
    if not isinstance(faces, list):
        raise ValueError(f"{path}: faces must be a list of {{{', '.join(_FACE_KEYS)}}} mappings")
    out = []
    for k, entry in enumerate(faces):
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: faces[{k}] must be a mapping with {', '.join(_FACE_KEYS)}")
        unknown = sorted(set(entry) - set(_FACE_KEYS) - set(_FACE_OPTIONAL))
        missing = [key for key in _FACE_KEYS if key not in entry]
        if unknown or missing:
            raise ValueError(f"{path}: faces[{k}]: unknown keys {unknown}, missing keys {missing}")
        image = str(entry["image"])
        if not image.startswith("data://") and not Path(image).expanduser().is_absolute():
            image = str(path.parent / image)
        try:
            nums = {key: float(entry[key]) for key in _FACE_KEYS[1:]}
        except (TypeError, ValueError):
            raise ValueError(f"{path}: faces[{k}]: x, y, z, yaw and width_m must be numbers") from None
        out.append(FaceBillboard(image, **nums, name=str(entry.get("name", ""))))
    return tuple(out)


def load_billboard_images(
    faces: list[FaceBillboard] | tuple[FaceBillboard, ...],
) -> tuple[list[tuple[np.ndarray, FaceBillboard]], list[FaceBillboard]]:
    """The (H, W, 3) uint8 RGB image of each billboard, and the billboards left out.

    A ``data://`` image whose file does not exist (the shared data are optional) is left
    out: returned in the second list. Any other image that cannot be read raises
    SimulationError (a wrong path in the user's own world).
    """
    from ntuhr_bringup.datapath import is_data_uri, resolve_data_uri

    placed, absent = [], []
    for f in faces:
        path = resolve_data_uri(f.image)
        if is_data_uri(f.image) and not Path(path).exists():
            absent.append(f)
            continue
        placed.append((load_image_rgb(path), f))
    return placed, absent


def load_image_rgb(path: str | Path) -> np.ndarray:
    """An image file (PNG, JPEG, PGM, ...) as an (H, W, 3) uint8 RGB array (for billboards)."""
    import cv2  # lazy

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise SimulationError(f"cannot read image {path}")
    return np.ascontiguousarray(img[..., ::-1])


# --------------------------------------------------------------------------------------
# PyBullet side
# --------------------------------------------------------------------------------------
MAX_BOXES_PER_BODY = 256  # 6,144 visual / 2,048 collision vertices: inside PyBullet's limits
# the 12 outward triangles of a box whose 8 corners are ordered (x, y, z) in {-1, 1}^3,
# corner index = 4 * (x > 0) + 2 * (y > 0) + (z > 0)
_BOX_TRIANGLES = [i for a, b, c, d in ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6),
                                       (0, 2, 6, 4), (1, 5, 7, 3))
                  for i in (a, b, c, a, c, d)]


class WorldBuilder:
    """Adds textured bodies to one PyBullet client.

    Parameters
    ----------
    pb : the ``pybullet`` module.
    client : the physics client id.
    texture_dir : where generated texture files go (PyBullet loads textures from files);
        a private temporary directory by default, removed by :meth:`close`.
    """

    def __init__(self, pb: Any, client: int, texture_dir: Path | None = None) -> None:
        self.pb = pb
        self.client = client
        self._tmp = None
        if texture_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="ntuhr-tex-")
            texture_dir = Path(self._tmp.name)
        self.texture_dir = Path(texture_dir)
        self._n = 0
        self.bodies: list[int] = []
        self.boxes: list[Box] = []

    def close(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def texture(self, rgb: np.ndarray) -> int:
        """Load an (H, W, 3) uint8 RGB image as a texture; returns its id."""
        import cv2  # lazy: only the simulation needs it

        img = np.asarray(rgb)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8 or min(img.shape[:2]) < 2:
            raise ValueError(f"texture must be an (H, W, 3) uint8 RGB image, got "
                             f"{img.shape} {img.dtype}")
        path = self.texture_dir / f"tex{self._n:04d}.png"
        self._n += 1
        if not cv2.imwrite(str(path), np.ascontiguousarray(img[..., ::-1])):
            raise SimulationError(f"cannot write texture file {path}")
        tex = self.pb.loadTexture(str(path), physicsClientId=self.client)
        if tex < 0:
            raise SimulationError(f"PyBullet could not load texture {path}")
        return int(tex)

    def _mesh_body(self, mesh: Mesh, collision_half: np.ndarray | None, texture: int,
                   position, yaw: float) -> int:
        pb, cid = self.pb, self.client
        vis = pb.createVisualShape(
            pb.GEOM_MESH, vertices=mesh.vertices, indices=mesh.indices, uvs=mesh.uvs,
            normals=mesh.normals, physicsClientId=cid,
        )
        if collision_half is not None:
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=collision_half.tolist(),
                                          physicsClientId=cid)
        else:
            col = -1
        if vis < 0 or (col < 0 and collision_half is not None):
            raise SimulationError("PyBullet refused a world shape")
        # static bodies in maximal coordinates: plain static rigid bodies, which Bullet skips
        # in the per-step multibody work (measured: 3x cheaper steps with 1,000 bodies)
        body = pb.createMultiBody(0.0, col, vis, list(position), yaw_to_quaternion(yaw),
                                  useMaximalCoordinates=True, physicsClientId=cid)
        pb.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1],
                             specularColor=[0, 0, 0], physicsClientId=cid)
        self.bodies.append(body)
        return int(body)

    def add_floor(self, rng: np.random.Generator, *, center=(0.0, 0.0), size_m=(20.0, 20.0),
                  tile_m: float = 1.0, friction: float = 1.0,
                  texture: np.ndarray | None = None) -> int:
        """The floor: an infinite collision plane at z = 0 (the returned body) and a textured
        slab as its visual (a separate body, refitted by :meth:`fit_floor`)."""
        if texture is None:
            texture = procedural_texture(rng, 256, beta=1.1, cutoff=0.5, contrast=0.8,
                                         tint=(0.95, 0.9, 0.8))
        self._floor_tex = self.texture(texture)
        self.floor_texture = np.asarray(texture)  # (H, W, 3) uint8: what the floor shows
        self._floor_tile = tile_m
        pb, cid = self.pb, self.client
        col = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
        body = pb.createMultiBody(0.0, col, -1, [0, 0, 0], [0, 0, 0, 1],
                                  useMaximalCoordinates=True, physicsClientId=cid)
        if col < 0 or body < 0:
            raise SimulationError("PyBullet refused the floor plane")
        pb.changeDynamics(body, -1, lateralFriction=friction, restitution=0.0,
                          physicsClientId=cid)
        # TinyRenderer draws a shape without a visual with its default look: the plane
        # would z-fight with the slab's top face (both at z = 0) and show through in some
        # views, one camera of the pair at a time. Never draw it.
        pb.changeVisualShape(body, -1, rgbaColor=[1, 1, 1, 0], physicsClientId=cid)
        self.bodies.append(int(body))
        self.floor = int(body)
        self.floor_visual = -1
        hx, hy = size_m[0] / 2, size_m[1] / 2
        self._floor_extent = (center[0] - hx, center[1] - hy, center[0] + hx, center[1] + hy)
        self._floor_slab(self._floor_extent)
        return self.floor

    def _floor_slab(self, extent: tuple[float, float, float, float]) -> None:
        x0, y0, x1, y1 = extent
        mesh = floor_mesh((x1 - x0, y1 - y0), self._floor_tile)
        if self.floor_visual >= 0:
            self.pb.removeBody(self.floor_visual, physicsClientId=self.client)
            self.bodies.remove(self.floor_visual)
        self.floor_visual = self._mesh_body(mesh, None, self._floor_tex,
                                            ((x0 + x1) / 2, (y0 + y1) / 2, 0.0), 0.0)
        self.floor_visual_mesh = mesh  # its mesh about the body's origin
        self._floor_extent = extent

    @property
    def floor_extent(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) [m] covered by the floor's visual."""
        return self._floor_extent

    def fit_floor(self, xmin: float, ymin: float, xmax: float, ymax: float) -> None:
        """Grow the floor's visual to cover the rectangle (world [m]) if it does not yet.

        The texture is anchored to the world (UVs in metres from the slab's corner, the
        slab corner snapped to whole texture repeats), so the floor looks the same after a
        refit."""
        x0, y0, x1, y1 = self._floor_extent
        if xmin >= x0 and ymin >= y0 and xmax <= x1 and ymax <= y1:
            return
        t = self._floor_tile
        nx0 = math.floor(min(x0, xmin) / t) * t
        ny0 = math.floor(min(y0, ymin) / t) * t
        nx1 = math.ceil(max(x1, xmax) / t) * t
        ny1 = math.ceil(max(y1, ymax) / t) * t
        self._floor_slab((nx0, ny0, nx1, ny1))

    def add_box(self, box: Box, texture: int, *, uv_offset=(0.0, 0.0), tile_m: float = 0.8,
                friction: float = 0.8) -> int:
        """One static textured box."""
        half = np.asarray(box.size, dtype=float) / 2
        if not np.all(np.isfinite(half)) or np.any(half <= 0):
            raise ValueError(f"box size {box.size} must be positive")
        body = self._mesh_body(box_mesh(box.size, tile_m, uv_offset), half, texture,
                               box.center, box.yaw)
        self.pb.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=self.client)
        self.boxes.append(box)
        return body

    def add_map(self, omap: OccupancyMap, config: WorldConfig, rng: np.random.Generator) -> list[int]:
        """Obstacle boxes for the occupied cells of ``omap``; returns the body ids.

        The boxes are grouped by ``config.chunk_m`` square tiles of the map into one static
        body each (a compound collision shape and one textured mesh): thousands of separate
        static bodies would make every physics step and every image slow (the Willow Garage
        map gives ~8,000 boxes).
        """
        boxes = map_boxes(omap, config)
        textures = [self.texture(procedural_texture(rng, config.texture_px))
                    for _ in range(config.n_textures)]
        chunks: dict[tuple[int, int], list[Box]] = {}
        for b in boxes:
            key = (math.floor(b.center[0] / config.chunk_m), math.floor(b.center[1] / config.chunk_m))
            chunks.setdefault(key, []).append(b)
        out = []
        for key in sorted(chunks):
            group = chunks[key]
            for i in range(0, len(group), MAX_BOXES_PER_BODY):
                part = group[i:i + MAX_BOXES_PER_BODY]
                tex = textures[int(rng.integers(len(textures)))]
                out.append(self.add_boxes(part, tex, rng=rng, tile_m=config.texture_tile_m))
        return out

    def add_boxes(self, boxes: list[Box], texture: int, *, rng: np.random.Generator,
                  tile_m: float = 0.8, friction: float = 0.8) -> int:
        """Several static boxes as one body; returns its id.

        Collision: one static triangle mesh of all the boxes (PyBullet's compound shapes hold
        at most 16 children; a concave mesh has no such limit and costs one broadphase
        entry). Visual: one mesh with metric UVs, a random texture offset per box.
        """
        if not boxes:
            raise ValueError("add_boxes needs at least one box")
        if len(boxes) > MAX_BOXES_PER_BODY:
            raise ValueError(f"{len(boxes)} boxes exceed {MAX_BOXES_PER_BODY} per body")
        pb, cid = self.pb, self.client
        sizes = np.array([b.size for b in boxes], dtype=float)
        if not np.all(np.isfinite(sizes)) or np.any(sizes <= 0):
            raise ValueError("box sizes must be positive")
        centers = np.array([b.center for b in boxes], dtype=float)
        yaws = np.array([b.yaw for b in boxes], dtype=float)
        origin = centers.mean(axis=0)
        rel = centers - origin
        verts, normals, uvs, idx = box_mesh_arrays(sizes, tile_m, rng.uniform(0, 1, (len(boxes), 2)),
                                                   rel, yaws)
        # collision: 8 corners and 12 triangles per box
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                           dtype=float)
        c, s_ = np.cos(yaws), np.sin(yaws)
        local = corners[None] * (sizes / 2)[:, None, :]  # (N, 8, 3)
        col_v = np.stack([c[:, None] * local[..., 0] - s_[:, None] * local[..., 1],
                          s_[:, None] * local[..., 0] + c[:, None] * local[..., 1],
                          local[..., 2]], axis=-1) + rel[:, None, :]
        col_i = (np.arange(len(boxes))[:, None] * 8 + np.array(_BOX_TRIANGLES)[None]).ravel()
        col_v = col_v.reshape(-1, 3).tolist()
        col_i = col_i.tolist()
        mesh = Mesh(verts.tolist(), normals.tolist(), uvs.tolist(), idx.tolist())
        col = pb.createCollisionShape(pb.GEOM_MESH, vertices=col_v, indices=col_i,
                                      flags=pb.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid)
        vis = pb.createVisualShape(pb.GEOM_MESH, vertices=mesh.vertices, indices=mesh.indices,
                                   uvs=mesh.uvs, normals=mesh.normals, physicsClientId=cid)
        if col < 0 or vis < 0:
            raise SimulationError(f"PyBullet refused a group of {len(boxes)} obstacle boxes")
        body = pb.createMultiBody(0.0, col, vis, origin.tolist(), [0, 0, 0, 1],
                                  useMaximalCoordinates=True, physicsClientId=cid)
        pb.changeVisualShape(body, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1],
                             specularColor=[0, 0, 0], physicsClientId=cid)
        pb.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=cid)
        self.bodies.append(int(body))
        self.boxes.extend(boxes)
        return int(body)

    def add_billboard(self, image: np.ndarray, x: float, y: float, z: float, yaw: float,
                      width_m: float, height_m: float | None = None,
                      thickness_m: float = 0.01) -> int:
        """A thin panel showing ``image`` (RGB uint8) upright, facing direction ``yaw``.

        (x, y, z) is the panel centre [m]; the image faces a viewer standing in front of it,
        along +yaw. ``height_m`` defaults to the image's aspect ratio.
        """
        img = np.asarray(image)
        if not (math.isfinite(width_m) and width_m > 0):
            raise ValueError(f"billboard width {width_m} must be positive [m]")
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        if height_m is None:
            height_m = width_m * img.shape[0] / max(img.shape[1], 1)
        tex = self.texture(img.astype(np.uint8) if img.dtype != np.uint8 else img)
        mesh = billboard_mesh(width_m, height_m, thickness_m)
        half = np.array([thickness_m, width_m, height_m]) / 2
        return self._mesh_body(mesh, half, tex, (x, y, z), yaw)
