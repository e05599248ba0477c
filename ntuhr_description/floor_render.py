"""The head camera images with the floor drawn in compiled code, the rest by TinyRenderer.

TinyRenderer (pybullet's software renderer) costs per pixel of each triangle's bounding box;
the floor, two triangles whose boxes cover the whole picture, was ~20 of the ~23 ms of a
320x240 image. :class:`CompositeRenderer` hides the floor's visual from TinyRenderer (it skips
a shape whose colour has zero alpha), renders the other bodies with it (few pixels: their
colour and depth buffer), draws the two floor triangles itself and keeps, per pixel, whichever
is nearer.

The floor is drawn as TinyRenderer draws a triangle (bullet3 ``examples/TinyRenderer``:
``our_gl.cpp`` and ``TinyRenderer.cpp``), step by step in the same number types, so each floor
pixel comes out the same, bit for bit: vertices taken to clip space in float32 with the
library's matrix products (sums from the last index down); triangles that cross the near
plane cut into a fan (coverage and depth from the cut pieces, the colour from barycentric
coordinates of the whole triangle); screen-space barycentric coordinates in float64 at integer
pixel positions, corrected for perspective; the depth test against the buffer cleared to
``-far``; the texel by ``modf`` wrap-around and truncation (no filtering); the colour
``int(ambient * c + diffuse * max(0, n . l) * c)``; the picture flipped to rows top-down.

What is not the same: where a body touches the floor (a wall's foot), the nearer of the two is
decided from TinyRenderer's depth output for the other bodies, which is float32 in [0, 1] and
keeps about 0.3 mm of the depth at 7 m (its last bit is not even monotonic in the depth); a
pixel whose wall and floor points lie that close may take the other one: 1-3 pixels in 32
views (tests/unit/description/test_render_cost.py bounds and locates them).
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

from ntuhr_bringup.numba_cache import configure

configure(__file__)  # a read-only install caches under $XDG_CACHE_HOME (before numba loads)

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

F32 = np.float32


@njit(cache=True)
def _dot4(a, b):
    """TinyRenderer's ``vec * vec`` on float32: the sum runs from the last index down."""
    r = a[3] * b[3]
    r = r + a[2] * b[2]
    r = r + a[1] * b[1]
    r = r + a[0] * b[0]
    return r


@njit(cache=True)
def _matmul(A, B):
    out = np.empty((A.shape[0], B.shape[1]), dtype=np.float32)
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            out[i, j] = _dot4(A[i, :], B[:, j])
    return out


@njit(cache=True)
def _bary(ax, ay, bx, by, cx, cy, px, py):
    """Screen-space barycentric coordinates in float64 (our_gl ``barycentric``)."""
    s0x, s0y, s0z = cx - ax, bx - ax, ax - px
    s1x, s1y, s1z = cy - ay, by - ay, ay - py
    ux = s0y * s1z - s0z * s1y
    uy = s0z * s1x - s0x * s1z
    uz = s0x * s1y - s0y * s1x
    if abs(uz) > 1e-2:
        return 1.0 - (ux + uy) / uz, uy / uz, ux / uz
    return -1.0, 1.0, 1.0


@njit(cache=True)
def _fmin(a, b):
    return a if a < b else b


@njit(cache=True)
def _fmax(a, b):
    return a if a > b else b


@njit(cache=True)
def _screen(vp, clip):
    """(3, 2) float32 screen points and (3,) w of a (4, 3) clip-space triangle."""
    s = _matmul(vp, clip)
    pts = np.empty((3, 2), dtype=np.float32)
    w = np.empty(3, dtype=np.float32)
    for k in range(3):
        w[k] = s[3, k]
        pts[k, 0] = s[0, k] / s[3, k]
        pts[k, 1] = s[1, k] / s[3, k]
    return pts, w


@njit(cache=True)
def _clip_edge(tri, a, b, verts, n):
    v0 = tri[:, a].copy()
    v1 = tri[:, b].copy()
    in0 = v0[3] > 0 and v0[2] > -v0[3]
    in1 = v1[3] > 0 and v1[2] > -v1[3]
    if not in0 and not in1:
        return n
    if in0 != in1:
        d0 = v0[2] + v0[3]
        d1 = v1[2] + v1[3]
        factor = np.float32(1.0 / np.float64(d1 - d0))
        new = np.empty(4, dtype=np.float32)
        for i in range(4):
            new[i] = (v0[i] * d1 - v1[i] * d0) * factor
        if in0:
            v1 = new
        else:
            v0 = new
    verts[n] = v0  # TinyRenderer never merges the repeated vertices: the fan keeps them
    verts[n + 1] = v1
    return n + 2


@njit(cache=True)
def _raster(clip, org, clipped, vp, uv, tex, light_z, ambient, diffuse_k, near, far, zbuf, rgb, cov):
    """Draw one triangle (``clip``: the piece that is rasterised; ``org``: the whole triangle
    whose barycentric coordinates give the colour) into ``zbuf``/``rgb`` (rows bottom-up)."""
    H, W = zbuf.shape
    th, tw = tex.shape[0], tex.shape[1]
    pts, w = _screen(vp, clip)
    opts, ow = _screen(vp, org)
    ax, ay = np.float64(pts[0, 0]), np.float64(pts[0, 1])
    bx, by = np.float64(pts[1, 0]), np.float64(pts[1, 1])
    cx, cy = np.float64(pts[2, 0]), np.float64(pts[2, 1])
    if not abs((cx - ax) * (by - ay) - (bx - ax) * (cy - ay)) > 1e-2:
        return  # degenerate: every pixel is rejected
    big = np.float32(3.4028234663852886e38)
    lo0, lo1, hi0, hi1 = big, big, -big, -big
    cl0, cl1 = np.float32(W - 1), np.float32(H - 1)
    zero = np.float32(0.0)
    for k in range(3):
        lo0 = _fmax(zero, _fmin(lo0, pts[k, 0]))
        hi0 = _fmin(cl0, _fmax(hi0, pts[k, 0]))
        lo1 = _fmax(zero, _fmin(lo1, pts[k, 1]))
        hi1 = _fmin(cl1, _fmax(hi1, pts[k, 1]))
    if not (lo0 <= hi0 and lo1 <= hi1):
        return
    z0, z1, z2 = np.float64(clip[2, 0]), np.float64(clip[2, 1]), np.float64(clip[2, 2])
    w0, w1, w2 = np.float64(w[0]), np.float64(w[1]), np.float64(w[2])
    oax, oay = np.float64(opts[0, 0]), np.float64(opts[0, 1])
    obx, oby = np.float64(opts[1, 0]), np.float64(opts[1, 1])
    ocx, ocy = np.float64(opts[2, 0]), np.float64(opts[2, 1])
    ow0, ow1, ow2 = np.float64(ow[0]), np.float64(ow[1]), np.float64(ow[2])
    one = np.float32(1.0)
    ftw, fth = np.float32(tw), np.float32(th)
    # each barycentric coordinate is affine in x along a row: only the span where all three
    # may be >= 0 (widened by 2 px against rounding) is tested exactly, as TinyRenderer does
    uz = (cx - ax) * (by - ay) - (bx - ax) * (cy - ay)
    x_first, x_last = int(lo0), int(hi0)
    for y in range(int(lo1), int(hi1) + 1):  # TinyRenderer goes column by column: the order
        if not np.float32(y) <= hi1:          # does not matter within one triangle
            break
        py = np.float64(y)
        # b2 = ux / uz, b1 = uy / uz, b0 = 1 - b1 - b2, each alpha + beta * px
        ux0 = (bx - ax) * (ay - py) - ax * (by - ay)
        uy0 = ax * (cy - ay) - (cx - ax) * (ay - py)
        a2, g2 = ux0 / uz, (by - ay) / uz
        a1, g1 = uy0 / uz, -(cy - ay) / uz
        a0, g0 = 1.0 - a1 - a2, -(g1 + g2)
        xl, xr = np.float64(x_first), np.float64(x_last)
        for al, be in ((a0, g0), (a1, g1), (a2, g2)):
            if be > 1e-12:
                xl = max(xl, -al / be - 2.0)
            elif be < -1e-12:
                xr = min(xr, -al / be + 2.0)
            elif al < -1e-6:
                xr = xl - 1.0
        if not (xl <= xr):  # an empty row (or a NaN bound: then the whole row is tested)
            if xl == xl and xr == xr:
                continue
            xl, xr = np.float64(x_first), np.float64(x_last)
        for x in range(max(x_first, int(math.floor(xl))), min(x_last, int(math.ceil(xr))) + 1):
            if not np.float32(x) <= hi0:
                break
            px = np.float64(x)
            b0, b1, b2 = _bary(ax, ay, bx, by, cx, cy, px, py)
            c0, c1, c2 = b0 / w0, b1 / w1, b2 / w2
            s = c0 + c1 + c2
            c0, c1, c2 = c0 / s, c1 / s, c2 / s
            depth = -1.0 * ((z2 * c2 + z1 * c1) + z0 * c0)
            if b0 < 0 or b1 < 0 or b2 < 0 or zbuf[y, x] > depth:
                continue
            if clipped:
                d0, d1, d2 = _bary(oax, oay, obx, oby, ocx, ocy, px, py)
                d0, d1, d2 = d0 / ow0, d1 / ow1, d2 / ow2
                s = d0 + d1 + d2
                f0, f1, f2 = np.float32(d0 / s), np.float32(d1 / s), np.float32(d2 / s)
            else:
                f0, f1, f2 = np.float32(c0), np.float32(c1), np.float32(c2)
                if depth < -far or depth > near:
                    continue  # TinyRenderer drops these only on triangles it did not cut
            # the normal: (0, 0, 1) at each vertex, interpolated and normalised in float32
            nz = (f2 + f1) + f0
            nz = nz * (one / np.float32(math.sqrt(nz * nz)))
            lam = _fmax(zero, nz * light_z)
            u = (uv[0, 2] * f2 + uv[0, 1] * f1) + uv[0, 0] * f0
            v = (uv[1, 2] * f2 + uv[1, 1] * f1) + uv[1, 0] * f0
            fu = np.float32(np.float64(u) - math.trunc(np.float64(u)))
            if fu < 0:
                fu = fu + one
            fv = np.float32(np.float64(v) - math.trunc(np.float64(v)))
            if fv < 0:
                fv = fv + one
            iu = min(max(int(fu * ftw), 0), tw - 1)
            iv = min(max(int(fv * fth), 0), th - 1)
            for ch in range(3):
                c = np.float32(tex[iv, iu, ch])
                val = ambient * c + ((diffuse_k * lam) * c)
                if val == val:
                    rgb[y, x, ch] = min(int(val), 255)
                else:
                    rgb[y, x, ch] = 0
            zbuf[y, x] = np.float32(depth)
            cov[y, x] = True


@njit(cache=True)
def render_floor(pmv, vp, verts, tris, uv, tex, light_z, ambient, diffuse_k, near, far,
                 zbuf, rgb, cov):
    """Draw the floor's triangles as TinyRenderer does (rows bottom-up, as its buffers).

    pmv : (4, 4) float32 projection x view x model. verts : (V, 4) float32 homogeneous model
    vertices. tris : (T, 3) vertex indices. uv : (V, 2) float32. tex : (th, tw, 3) uint8 in
    TinyRenderer's texel order (row 0 = the image's last row). zbuf : (H, W) float32 filled
    with ``-far``; rgb : (H, W, 3) uint8; cov : (H, W) bool, set where the floor is drawn.
    """
    fan = np.empty((6, 4), dtype=np.float32)
    for t in range(tris.shape[0]):
        org = np.empty((4, 3), dtype=np.float32)
        tuv = np.empty((2, 3), dtype=np.float32)
        for k in range(3):
            vk = tris[t, k]
            for i in range(4):
                org[i, k] = _dot4(pmv[i, :], verts[vk])
            tuv[0, k] = uv[vk, 0]
            tuv[1, k] = uv[vk, 1]
        if org[3, 0] < 0 and org[3, 1] < 0 and org[3, 2] < 0:
            continue
        # cut at the near plane unless every vertex is in front (one call site, a runtime
        # flag: numba compiles the rasteriser once)
        clipped = not (org[3, 0] >= 0 and org[3, 1] >= 0 and org[3, 2] >= 0)
        if clipped:
            n = np.int64(0)
            for e in range(3):  # edges 0-1, 1-2, 2-0
                n = _clip_edge(org, e, (e + 1) % 3, fan, n)
        else:
            for k in range(3):
                fan[k] = org[:, k]
            n = np.int64(3)
        piece = np.empty((4, 3), dtype=np.float32)
        for i in range(1, n - 1):
            for r in range(4):
                piece[r, 0] = fan[0, r]
                piece[r, 1] = fan[i, r]
                piece[r, 2] = fan[i + 1, r]
            _raster(piece, org, clipped, vp, tuv, tex, light_z, ambient, diffuse_k, near, far, zbuf, rgb, cov)


@njit(cache=True)
def _depth_output(zc, near, far):
    """TinyRenderer's depth output in [0, 1] (float32) of its buffer value ``-zc``."""
    num = far * (near + zc)
    return np.float32(np.float64(num) / (2.0 * np.float64(far) * np.float64(near) + np.float64(far * zc)
                                         - np.float64(near * zc)))


@njit(cache=True)
def composite(rgba, d_other, zbuf, frgb, cov, near, far, out, depth_out):
    """Keep, per pixel, the floor or the other bodies, whichever is nearer.

    rgba : (H, W, 4) uint8 and d_other : (H, W) float32 TinyRenderer's picture of the other
    bodies and its depth output in [0, 1] (rows top-down); zbuf, frgb, cov : the floor's
    buffers from :func:`render_floor` (rows bottom-up). out : (H, W, 3) uint8. depth_out :
    (H, W) float32 filled with the depth output as TinyRenderer gives it, or a (0, 0) array.
    """
    H, W = zbuf.shape
    want_depth = depth_out.shape[0] == H
    sky = _depth_output(far, near, far)  # what TinyRenderer gives where it drew nothing
    for r in range(H):
        y = H - 1 - r
        for x in range(W):
            floor = False
            if cov[y, x]:
                d = d_other[r, x]
                # nearer in TinyRenderer's own depth output; equal there: the other body
                floor = d >= sky or _depth_output(-zbuf[y, x], near, far) < d
            if floor:
                for c in range(3):
                    out[r, x, c] = frgb[y, x, c]
                if want_depth:
                    depth_out[r, x] = _depth_output(-zbuf[y, x], near, far)
            else:
                for c in range(3):
                    out[r, x, c] = rgba[r, x, c]
                if want_depth:
                    depth_out[r, x] = d_other[r, x]


_compiled = False


def ensure_compiled() -> float:
    """Compile (or load from numba's cache) the kernels on a tiny floor; return the seconds.

    The first call in a process does the work; when numba had to compile (a fresh install or
    changed code: ~10-50 s on this machine) one line on stderr says so. Later processes
    load the machine code from the cache in well under a second.
    """
    global _compiled
    if _compiled:
        return 0.0
    t0 = time.perf_counter()
    P = np.eye(4, dtype=np.float32)
    P[2, 2], P[2, 3], P[3, 2], P[3, 3] = -1.001, -0.02, -1.0, 0.0
    view = np.eye(4, dtype=np.float32)
    view[2, 3] = -1.0
    pmv = _matmul(P, _matmul(view, np.eye(4, dtype=np.float32)))
    verts = np.array([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1], [-1, 1, 0, 1]], dtype=np.float32)
    tris = np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float32)
    tex = np.zeros((2, 2, 3), dtype=np.uint8)
    vp = np.eye(4, dtype=np.float32)
    f32 = np.float32
    for far in (f32(-0.5), f32(20.0)):  # the floor behind and in front of the near plane
        pmv[3, 3] = far
        zbuf = np.full((4, 4), f32(-20.0), dtype=np.float32)
        rgb = np.zeros((4, 4, 3), dtype=np.uint8)
        cov = np.zeros((4, 4), dtype=np.bool_)
        render_floor(pmv, vp, verts, tris, uv, tex, f32(1.0), f32(0.6), f32(0.5), f32(0.01),
                     f32(20.0), zbuf, rgb, cov)
    for depth in ((4, 4), (0, 0)):
        composite(np.zeros((4, 4, 4), dtype=np.uint8), np.ones((4, 4), dtype=np.float32), zbuf, rgb,
                  cov, f32(0.01), f32(20.0), np.empty((4, 4, 3), dtype=np.uint8),
                  np.empty(depth, dtype=np.float32))
    _compiled = True
    dt = time.perf_counter() - t0
    misses = sum(sum(k.stats.cache_misses.values()) for k in (render_floor, composite, _matmul))
    if misses:
        where = os.environ.get("NUMBA_CACHE_DIR") or str(Path(__file__).resolve().parent / "__pycache__")
        print(f"ntuhr_description: compiled the floor renderer with numba in {dt:.1f} s "
              f"(cached in {where}; later runs load it)", file=sys.stderr, flush=True)
    return dt


def _gl_matrix(m16) -> np.ndarray:
    """(4, 4) float32 row-major from pybullet's column-major 16 floats."""
    return np.asarray(m16, dtype=np.float32).reshape(4, 4).T.copy()


class CompositeRenderer:
    """Head camera images of ``sim`` (a :class:`~ntuhr_description.sim.Simulation`): the
    floor drawn here, the other bodies by TinyRenderer, the nearer kept.

    :meth:`render` takes and returns what ``Simulation._render`` does. The floor's visual
    is hidden from TinyRenderer while this renderer lives; :meth:`close` shows it again.
    """

    def __init__(self, sim) -> None:
        cc = sim.config.camera
        if cc.shadows:
            raise ValueError("the composite renderer draws the floor without shadows: "
                             "set camera shadows off or use the tiny renderer")
        ensure_compiled()
        self.sim = sim
        self._floor_body, self._floor_mesh = -1, None
        self._sync_floor()
        W, H = cc.width, cc.height
        vp = np.eye(4, dtype=np.float32)
        vp[0, 3] = vp[0, 0] = F32(W / F32(2.0))
        vp[1, 3] = vp[1, 1] = F32(H / F32(2.0))
        vp[2, 3] = vp[2, 2] = F32(0.5)
        self._vp = vp
        proj = np.asarray(sim._proj, dtype=np.float32)  # noqa: SLF001 - the same matrix as TinyRenderer's
        self._P = _gl_matrix(proj)
        self._near = F32(proj[14] / F32(proj[10] - F32(1.0)))
        self._far = F32(proj[14] / F32(proj[10] + F32(1.0)))
        light = np.asarray(cc.light_direction, dtype=np.float32).astype(np.float64)
        lx, ly, lz = (float(c) for c in light)
        light = light * (1.0 / math.sqrt(lx * lx + ly * ly + lz * lz))
        self._light_z = F32(light[2])
        self._ambient, self._diffuse = F32(cc.ambient), F32(cc.diffuse)

    def _sync_floor(self) -> None:
        """Take the floor's current visual (a map load refits it) and hide it from TinyRenderer."""
        world, pb, cid = self.sim.world, self.sim.pb, self.sim.client
        body, mesh, texture = world.floor_visual, world.floor_visual_mesh, world.floor_texture
        if body == self._floor_body and mesh is self._floor_mesh:
            return
        pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=cid)
        R = np.asarray(pb.getMatrixFromQuaternion(orn), dtype=np.float64).reshape(3, 3)
        if not np.array_equal(R, np.eye(3)):
            raise ValueError("the floor's visual must not be turned")
        model = np.eye(4, dtype=np.float32)
        model[:3, 3] = np.asarray(pos, dtype=np.float32)
        self._model = model
        v = np.asarray(mesh.vertices, dtype=np.float32)
        if not np.all(np.asarray(mesh.normals) == [0.0, 0.0, 1.0]) or np.any(v[:, 2] != 0):
            raise ValueError("the floor's visual must be flat at z = 0 with normals +z")
        self._verts = np.hstack([v, np.ones((len(v), 1), dtype=np.float32)])
        self._tris = np.asarray(mesh.indices, dtype=np.int64).reshape(-1, 3)
        self._uv = np.asarray(mesh.uvs, dtype=np.float32)
        # TinyRenderer flips a texture's rows as it takes it: texel row 0 = the image's last
        self._tex = np.ascontiguousarray(np.asarray(texture, dtype=np.uint8)[::-1])
        pb.changeVisualShape(body, -1, rgbaColor=[1, 1, 1, 0], physicsClientId=cid)
        self._floor_body, self._floor_mesh = body, mesh

    def close(self) -> None:
        if self._floor_body >= 0:
            try:
                self.sim.pb.changeVisualShape(self._floor_body, -1, rgbaColor=[1, 1, 1, 1],
                                              physicsClientId=self.sim.client)
            except Exception:  # noqa: BLE001 - the client is gone
                pass
            self._floor_body = -1

    def render(self, T: np.ndarray, depth: bool = False):
        """(H, W, 3) uint8 RGB seen from the camera link pose ``T`` (4, 4) in the world (x
        forward, z up, as ``Simulation.camera_poses`` gives it); with ``depth`` also (H, W)
        float32 depth along the optical axis [m]."""
        self._sync_floor()
        sim, cc = self.sim, self.sim.config.camera
        pb = sim.pb
        eye = T[:3, 3]
        view = pb.computeViewMatrix(eye.tolist(), (eye + T[:3, 0]).tolist(), T[:3, 2].tolist())
        w, h, rgba, zb, _ = pb.getCameraImage(
            cc.width, cc.height, view, sim._proj, renderer=pb.ER_TINY_RENDERER,  # noqa: SLF001
            shadow=0, lightDirection=list(cc.light_direction),
            lightAmbientCoeff=cc.ambient, lightDiffuseCoeff=cc.diffuse, lightSpecularCoeff=0.0,
            flags=pb.ER_NO_SEGMENTATION_MASK, physicsClientId=sim.client,
        )
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)
        d_other = np.asarray(zb, dtype=np.float32).reshape(h, w)
        pmv = _matmul(self._P, _matmul(_gl_matrix(view), self._model))
        zbuf = np.full((h, w), -self._far, dtype=np.float32)
        frgb = np.empty((h, w, 3), dtype=np.uint8)
        cov = np.zeros((h, w), dtype=np.bool_)
        render_floor(pmv, self._vp, self._verts, self._tris, self._uv, self._tex, self._light_z,
                     self._ambient, self._diffuse, self._near, self._far, zbuf, frgb, cov)
        out = np.empty((h, w, 3), dtype=np.uint8)
        dd = np.empty((h, w) if depth else (0, 0), dtype=np.float32)
        composite(rgba, d_other, zbuf, frgb, cov, self._near, self._far, out, dd)
        if not depth:
            return out
        n, f = cc.near_m, cc.far_m  # as Simulation._render turns the buffer into metres
        return out, (f * n / (f - (f - n) * dd.astype(np.float64))).astype(np.float32)
