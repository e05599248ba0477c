"""Compiled loops of the matcher (numba, ``@njit(cache=True)``).

The loops that numpy cannot vectorise without touching the whole cost volume several times:

* :func:`aggregate_wta` -- the raw cost, the two-sided edge-aware recursion down the columns
  and along the rows (Yang 2012, :class:`ntuhr_vision.matching.RecursiveFilter`), the
  winner-takes-all with uniqueness and sub-pixel fit, and the right view's winners read off
  the left volume, fused so that the (H, W, D) volume is written once and read once: the
  downward sweep stores its running sums, the upward sweep recomputes the raw cost, finishes
  the column recursion one row at a time, runs the row recursion on that row (in cache) and
  takes its winners at once.
* the winner-update search's refinement (:mod:`ntuhr_vision.wus`) and the candidate-only
  support-weight window sum (:func:`asw_at_candidates`).

numba compiles each kernel the first time it is used in a fresh environment (measured in
docs/vision.md) and caches the machine code; :func:`ensure_compiled` compiles them all on
tiny inputs, says so on stderr when it had to compile, and returns the time it took. The
cache lives beside this file, or, when that folder is not writable (a read-only install),
under ``$XDG_CACHE_HOME/ntuhr/numba`` (``NUMBA_CACHE_DIR`` set by the user wins).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path


def _cache_dir() -> str | None:
    """NUMBA_CACHE_DIR to use, or None when numba's default (beside the source) is writable."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    here = Path(__file__).resolve().parent
    pycache = here / "__pycache__"
    if os.access(pycache if pycache.is_dir() else here, os.W_OK):
        return None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    for root in (Path(base), Path(tempfile.gettempdir())):
        target = root / "ntuhr" / "numba"
        try:
            target.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(target, os.W_OK):
            return str(target)
    return None


_fallback = _cache_dir()
if _fallback is not None:  # must be set before numba reads its configuration
    os.environ["NUMBA_CACHE_DIR"] = _fallback

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

BIG = np.float32(1e6)  # cost of an impossible candidate (same as matching._BIG)


@njit(cache=True, fastmath=True)
def _raw_row(fl, fr_rev, y, dmin, nd, a, tc, tg, border, out):
    """Raw costs of row y into out (W, nd): truncated colour + gradient differences of left
    (y, x) and right (y, x - dmin - k); ``fr_rev`` holds the right planes mirrored so that
    the k loop reads forward (and vectorises). Matches outside the right image cost border."""
    w = fl.shape[2]
    mix = (np.float32(1.0) - a) / np.float32(3.0)
    for x in range(w):
        l0, l1, l2, l3 = fl[0, y, x], fl[1, y, x], fl[2, y, x], fl[3, y, x]
        kmax = min(nd, x - dmin + 1)
        j0 = w - 1 - x + dmin  # mirrored column of xr = x - dmin (k = 0)
        r0, r1, r2, r3 = fr_rev[0, y], fr_rev[1, y], fr_rev[2, y], fr_rev[3, y]
        o = out[x]
        for k in range(max(kmax, 0)):
            j = j0 + k
            c = (abs(l0 - r0[j]) + abs(l1 - r1[j]) + abs(l2 - r2[j])) * mix
            c = min(c, tc)
            g = min(abs(l3 - r3[j]), tg)
            o[k] = g * a + c
        for k in range(max(kmax, 0), nd):
            o[k] = border


@njit(cache=True, fastmath=True, inline="always")
def _winner(c, cand, dmin, uniqueness, subpixel, equiangular):
    """Winner of one pixel's aggregated costs c (nd,): (disparity [px], cost, not unique).

    cand (K,) int32 candidate disparities (-1 = none; K = 0: every disparity)."""
    nd = c.shape[0]
    arg = 0
    best = c[0]
    if cand.shape[0] == 0:
        for k in range(1, nd):  # a min reduction (vectorised), then its first index
            if c[k] < best:
                best = c[k]
        for k in range(nd):
            if c[k] == best:
                arg = k
                break
    else:
        best = BIG
        for j in range(cand.shape[0]):
            k = cand[j] - dmin
            if k >= 0 and k < nd and (c[k] < best or (c[k] == best and k < arg)):
                best = c[k]
                arg = k
    nu = False
    if uniqueness > 0:
        second = BIG
        for k in range(0, arg - 1):
            if c[k] < second:
                second = c[k]
        for k in range(arg + 2, nd):
            if c[k] < second:
                second = c[k]
        nu = second < BIG and best >= second * (np.float32(1.0) - uniqueness)
    dv = np.float32(dmin + arg)
    if subpixel and arg > 0 and arg < nd - 1:
        cm = c[arg - 1]
        cp = c[arg + 1]
        if cm < BIG and cp < BIG:
            if equiangular:
                den = np.float32(2.0) * (max(cm, cp) - best)
            else:
                den = np.float32(2.0) * (cm - np.float32(2.0) * best + cp)
            if den > 1e-9:
                delta = (cm - cp) / den
                if delta > 0.5:
                    delta = np.float32(0.5)
                elif delta < -0.5:
                    delta = np.float32(-0.5)
                dv += delta
    return dv, best, nu


@njit(cache=True, fastmath=True)
def aggregate_wta(fl, fr, dmin, nd, a, tc, tg, border, av, inv_nv, ah, inv_nh,
                  cand, uniqueness, subpixel, equiangular, want_right):
    """Aggregated costs and their winners, left view (and the right view's, read off them).

    fl, fr : (4, H, W) float32 feature planes (Y, Cb, Cr, d/dx Y); disparities dmin..dmin+nd-1.
    a, tc, tg, border : float32 gradient weight, (1 - a) tau_color, tau_grad, cost of a match
        outside the right image. av / ah : (H, W) float32 links to the pixel above / left,
        inv_nv / inv_nh : (H, W) their normalisers (reciprocal of the sweeps of a ones image).
    cand : (H, W, K) int32 candidate disparities (-1 = none): the winner is taken among them
        only; K = 0 means every disparity. uniqueness : 0 = off, else the best cost must lie
        below (1 - uniqueness) times the best one more than 1 px from it.
    Returns disp (H, W) float32 [px] (sub-pixel when asked), best cost (H, W) float32,
    not_unique (H, W) bool and the right view's integer winners (H, W) float32.
    """
    nch, h, w = fl.shape
    fr_rev = np.ascontiguousarray(fr[:, :, ::-1])
    e = np.empty((w, nd), np.float32)  # raw costs of one row
    c_down = np.empty((h, w, nd), np.float32)
    for y in range(h):
        _raw_row(fl, fr_rev, y, dmin, nd, a, tc, tg, border, e)
        if y == 0:
            c_down[0] = e
            continue
        for x in range(w):
            link = av[y, x]
            prev = c_down[y - 1, x]
            cur = c_down[y, x]
            ex = e[x]
            for k in range(nd):
                cur[k] = prev[k] * link + ex[k]
    up = np.empty((w, nd), np.float32)  # the upward sweep's running sums, one row
    row = np.empty((w, nd), np.float32)  # the column-aggregated row (then its right-to-left sums)
    fwd = np.empty((w, nd), np.float32)  # its left-to-right sums, then the final costs
    disp = np.empty((h, w), np.float32)
    best_out = np.empty((h, w), np.float32)
    not_unique = np.zeros((h, w), np.bool_)
    disp_r = np.zeros((h, w), np.float32)
    best_r = np.empty(w, np.float32)
    for y in range(h - 1, -1, -1):
        _raw_row(fl, fr_rev, y, dmin, nd, a, tc, tg, border, e)
        # finish the column recursion of row y
        for x in range(w):
            nv = inv_nv[y, x]
            cd = c_down[y, x]
            ux, rx, ex = up[x], row[x], e[x]
            if y == h - 1:
                for k in range(nd):
                    ux[k] = ex[k]
                    rx[k] = cd[k] * nv
            else:
                link = av[y + 1, x]
                for k in range(nd):
                    t = ux[k] * link
                    ux[k] = ex[k] + t
                    rx[k] = (cd[k] + t) * nv
        # the row recursion: left to right, then right to left completing each pixel
        fwd[0] = row[0]
        for x in range(1, w):
            link = ah[y, x]
            fp, fx, rx = fwd[x - 1], fwd[x], row[x]
            for k in range(nd):
                fx[k] = fp[k] * link + rx[k]
        for x in range(w - 1, -1, -1):
            fx = fwd[x]
            if x < w - 1:
                link = ah[y, x + 1]
                rn, rx = row[x + 1], row[x]
                for k in range(nd):
                    t = rn[k] * link
                    rx[k] += t
                    fx[k] += t
            nh = inv_nh[y, x]
            lim = max(min(x - dmin + 1, nd), 0)  # column x admits d <= x only
            for k in range(lim):
                fx[k] *= nh
            for k in range(lim, nd):
                fx[k] = BIG
        for x in range(w):
            disp[y, x], best_out[y, x], not_unique[y, x] = _winner(
                fwd[x], cand[y, x], dmin, uniqueness, subpixel, equiangular)
        if want_right:
            for x in range(w):
                best_r[x] = BIG
            for x in range(w):
                fx = fwd[x]
                for k in range(min(nd, x - dmin + 1)):
                    xr = x - dmin - k  # right pixel xr gets C(x, d); ties keep the smaller d
                    if fx[k] < best_r[xr]:
                        best_r[xr] = fx[k]
                        disp_r[y, xr] = np.float32(dmin + k)
    return disp, best_out, not_unique, disp_r


@njit(cache=True)
def recursive_links(ycc, lam, inv_gamma_c):
    """Links to the pixel above / to the left, ``lam exp(-max_c |dc| / gamma_c)``, and the
    reciprocals of the two-sided sweeps of a ones image (the normalisers). ycc (H, W, 3)."""
    h, w, _ = ycc.shape
    av = np.zeros((h, w), np.float32)
    ah = np.zeros((h, w), np.float32)
    for y in range(h):
        for x in range(w):
            if y > 0:
                m = max(abs(ycc[y, x, 0] - ycc[y - 1, x, 0]), abs(ycc[y, x, 1] - ycc[y - 1, x, 1]),
                        abs(ycc[y, x, 2] - ycc[y - 1, x, 2]))
                av[y, x] = lam * np.exp(-m * inv_gamma_c)
            if x > 0:
                m = max(abs(ycc[y, x, 0] - ycc[y, x - 1, 0]), abs(ycc[y, x, 1] - ycc[y, x - 1, 1]),
                        abs(ycc[y, x, 2] - ycc[y, x - 1, 2]))
                ah[y, x] = lam * np.exp(-m * inv_gamma_c)
    inv_nv = np.empty((h, w), np.float32)
    inv_nh = np.empty((h, w), np.float32)
    down = np.empty(h, np.float32)
    for x in range(w):
        down[0] = 1.0
        for y in range(1, h):
            down[y] = down[y - 1] * av[y, x] + np.float32(1.0)
        upv = np.float32(1.0)
        inv_nv[h - 1, x] = np.float32(1.0) / down[h - 1]
        for y in range(h - 2, -1, -1):
            t = upv * av[y + 1, x]
            upv = np.float32(1.0) + t
            inv_nv[y, x] = np.float32(1.0) / (down[y] + t)
    right = np.empty(w, np.float32)
    for y in range(h):
        right[0] = 1.0
        for x in range(1, w):
            right[x] = right[x - 1] * ah[y, x] + np.float32(1.0)
        lft = np.float32(1.0)
        inv_nh[y, w - 1] = np.float32(1.0) / right[w - 1]
        for x in range(w - 2, -1, -1):
            t = lft * ah[y, x + 1]
            lft = np.float32(1.0) + t
            inv_nh[y, x] = np.float32(1.0) / (right[x] + t)
    return av, ah, inv_nv, inv_nh


_KERNELS: list = []  # filled by the modules that define kernels, for ensure_compiled
_compiled_once = False


def ensure_compiled() -> float:
    """Compile (or load from the cache) every kernel on tiny inputs; return the seconds spent.

    The first call in a process does the work; when numba had to compile (nothing cached
    yet, or the code changed) one line on stderr says so and how long it took.
    """
    global _compiled_once
    if _compiled_once:
        return 0.0
    t0 = time.perf_counter()
    from ntuhr_vision import matching  # noqa: F401  (imports the kernel-defining modules)

    for warm in _WARMUPS:
        warm()
    dt = time.perf_counter() - t0
    misses = sum(sum(f.stats.cache_misses.values()) for f in _all_dispatchers())
    _compiled_once = True
    if misses:
        where = os.environ.get("NUMBA_CACHE_DIR") or str(Path(__file__).resolve().parent / "__pycache__")
        print(f"ntuhr_vision: compiled {misses} matcher kernels with numba in {dt:.1f} s "
              f"(cached in {where}; later runs load them)", file=sys.stderr, flush=True)
    return dt


def _all_dispatchers() -> list:
    return [aggregate_wta, recursive_links, *_KERNELS]


def _warm_aggregate() -> None:
    rng = np.random.default_rng(0)
    fl = rng.random((4, 6, 9), dtype=np.float32)
    ycc = rng.random((6, 9, 3), dtype=np.float32)
    av, ah, nv, nh = recursive_links(ycc, np.float32(0.9), np.float32(0.1))
    for cand in (np.zeros((6, 9, 0), np.int32), np.zeros((6, 9, 2), np.int32)):
        aggregate_wta(fl, fl, 0, 4, np.float32(0.9), np.float32(0.7), np.float32(2.0), np.float32(2.5),
                      av, nv, ah, nh, cand, np.float32(0.1), True, True, True)


_WARMUPS: list = [_warm_aggregate]
