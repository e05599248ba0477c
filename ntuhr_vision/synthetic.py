"""Synthetic rectified stereo pairs with exact ground truth, for tests and benchmarks.

A scene is a stack of textured layers, each a plane with an affine left-view disparity
``d(x, y) = d0 + dx * x + dy * y`` [px] covering a rectangle of the left image (the
background covers everything). The left image shows, per pixel, the nearest (largest
disparity) layer there; the right image is rendered by inverse mapping: right pixel
``x_r`` sees a layer at the left column ``x`` solving ``x - d(x, y) = x_r``, and the
nearest layer that covers that ``x`` wins. Textures are painted on the layers (sampled with
``cv2.remap``), so the pair is exactly consistent with the returned disparity and
occlusion mask, to sub-pixel precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Layer:
    """A textured plane. rect = (x0, y0, x1, y1) in left pixels, None = whole image."""

    d0: float
    dx: float = 0.0
    dy: float = 0.0
    rect: tuple[int, int, int, int] | None = None


@dataclass(frozen=True)
class SyntheticPair:
    left: np.ndarray  # (H, W, 3) uint8 RGB
    right: np.ndarray
    disparity: np.ndarray  # (H, W) float32 [px], left view
    occluded: np.ndarray  # (H, W) bool: left pixels not visible in the right image


def random_texture(shape: tuple[int, int], rng: np.random.Generator, blur_px: float = 1.0) -> np.ndarray:
    """(H, W, 3) uint8 random colour texture, lightly blurred (band-limited for sub-pixel shifts)."""
    tex = rng.uniform(0, 255, size=shape + (3,)).astype(np.float32)
    if blur_px > 0:
        tex = cv2.GaussianBlur(tex, (0, 0), blur_px)
    # stretch back to the full range the blur compressed
    lo, hi = np.percentile(tex, [1, 99])
    return np.clip((tex - lo) * (255.0 / max(hi - lo, 1e-3)), 0, 255).astype(np.uint8)


def _layer_disp(layer: Layer, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return layer.d0 + layer.dx * x + layer.dy * y


def _covers(layer: Layer, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    if layer.rect is None:
        return np.ones(np.broadcast(x, y).shape, bool)
    x0, y0, x1, y1 = layer.rect
    return (x >= x0) & (x < x1) & (y >= y0) & (y < y1)


def render_layers(layers: list[Layer], size: tuple[int, int], rng: np.random.Generator,
                  blur_px: float = 2.5) -> SyntheticPair:
    """Render a layered scene. size = (W, H); the first layer should be the background."""
    w, h = size
    pad = 128  # textures extend beyond the image so shifted samples stay textured
    textures = [random_texture((h, w + 2 * pad), rng, blur_px) for _ in layers]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    # left view: the nearest covering layer (largest disparity) per pixel
    best = np.full((h, w), -np.inf, np.float32)
    owner = np.full((h, w), -1, np.int32)
    for i, layer in enumerate(layers):
        d = _layer_disp(layer, xs, ys)
        take = _covers(layer, xs, ys) & (d > best)
        best[take] = d[take]
        owner[take] = i
    left = np.zeros((h, w, 3), np.uint8)
    for i in range(len(layers)):
        m = owner == i
        left[m] = textures[i][:, pad : pad + w][m]
    # right view: for each layer, the left column it shows at each right pixel
    best_r = np.full((h, w), -np.inf, np.float32)
    right = np.zeros((h, w, 3), np.uint8)
    for i, layer in enumerate(layers):
        # x - (d0 + dx x + dy y) = xr  ->  x = (xr + d0 + dy y) / (1 - dx)
        xl = (xs + layer.d0 + layer.dy * ys) / (1.0 - layer.dx)
        d = _layer_disp(layer, xl, ys)
        # the layer must be the visible one at xl in its own right: covered by it
        take = _covers(layer, np.floor(xl), ys) & (d > best_r)
        if not take.any():
            continue
        sample = cv2.remap(textures[i], (xl + pad).astype(np.float32), ys, cv2.INTER_LANCZOS4,
                           borderMode=cv2.BORDER_REFLECT)
        best_r[take] = d[take]
        right[take] = sample[take]
    # occlusion: the left pixel's match shows a nearer layer in the right view
    xr = np.rint(xs - best).astype(np.int64)
    inside = (xr >= 0) & (xr < w)
    seen = np.where(inside, best_r[ys.astype(np.int64), np.clip(xr, 0, w - 1)], np.inf)
    occluded = ~inside | (seen > best + 0.5)
    return SyntheticPair(left, right, best.astype(np.float32), occluded)


def plane_pair(disparity_px: float, size: tuple[int, int] = (320, 240),
               rng: np.random.Generator | None = None) -> SyntheticPair:
    """A fronto-parallel textured plane at a constant disparity."""
    return render_layers([Layer(disparity_px)], size, rng or np.random.default_rng(0))


def step_pair(background_px: float, foreground_px: float, size: tuple[int, int] = (320, 240),
              rng: np.random.Generator | None = None) -> SyntheticPair:
    """A textured box (the middle third of the image) in front of a textured background."""
    w, h = size
    rect = (w // 3, h // 4, 2 * w // 3, 3 * h // 4)
    return render_layers([Layer(background_px), Layer(foreground_px, rect=rect)], size,
                         rng or np.random.default_rng(0))


def raycast_depth(camera, mount, base, boxes: list[tuple[float, float, float, float, float]] = ()
                  ) -> np.ndarray:
    """Depth image [m] (optical z, NaN = nothing hit) of a flat floor z = 0 with boxes.

    camera : :class:`ntuhr_vision.depth.StereoCamera`; mount : :class:`ntuhr_vision.mapping.CameraMount`;
    base : :class:`ntuhr_common.types.Pose2D` or a (4, 4) base_link pose; boxes : (x0, x1, y0, y1, height) [m] in the
    map frame, standing on the floor. For mapping tests and the simulated-rig benchmarks.
    """
    vs, us = np.mgrid[0 : camera.height, 0 : camera.width].astype(float)
    rays = np.stack([(us - camera.cx) / camera.fx, (vs - camera.cy) / camera.fy, np.ones_like(us)], axis=-1)
    rot, origin = mount.optical_in_map(base)
    dirs = rays @ rot.T  # map-frame direction per unit of optical z
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dirs[..., 2] < 0, -origin[2] / dirs[..., 2], np.inf)
        for x0, x1, y0, y1, hgt in boxes:
            ta = (np.array([x0, y0, 0.0]) - origin) / dirs
            tb = (np.array([x1, y1, hgt]) - origin) / dirs
            tmin = np.nanmax(np.minimum(ta, tb), axis=-1)
            tmax = np.nanmin(np.maximum(ta, tb), axis=-1)
            hit = (tmax >= tmin) & (tmin > 0) & (tmin < t)
            t = np.where(hit, tmin, t)
    return np.where(np.isfinite(t), t, np.nan).astype(np.float32)
