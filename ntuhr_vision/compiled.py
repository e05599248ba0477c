"""Compiled loops of the matcher (numba, ``@njit(cache=True)``).

The loops that numpy cannot vectorise without touching the whole cost volume several times:

* :func:`aggregate_wta` -- the raw cost, the two-sided edge-aware recursion down the columns
  and along the rows (Yang 2012, :class:`ntuhr_vision.matching.RecursiveFilter`), the
  winner-takes-all with uniqueness and sub-pixel fit, and the right view's winners read off
  the left volume, fused so that no (H, W, D) volume is ever stored: the downward sweep
  keeps the running sums of one row in eight, the upward sweep recomputes a block of eight
  rows from there (in cache), finishes the column recursion one row at a time, runs the
  row recursion on that row and takes its winners at once. Rows are (W, D) slabs, so the
  loops over a column's disparities are contiguous vector loops. It releases the GIL
  (``nogil``): the stereo node's callbacks keep running while its worker thread matches
  (no CPU saved).
* the winner-update search's refinement (:mod:`ntuhr_vision.wus`) and the candidate-only
  support-weight window sum (:func:`asw_at_candidates`).
* the report-mode matcher (:mod:`ntuhr_vision.report_asw`): Yoon-Kweon's window sum with the
  report's raw cost at any candidate set (:func:`report_costs`), the ordering constraint on
  the choice and one-to-one uniqueness (:func:`report_select`).

numba compiles each kernel the first time it is used in a fresh environment (measured in
docs/vision.md) and caches the machine code; :func:`ensure_compiled` compiles a group of
them on tiny inputs (the default matcher's, the winner-update search's, the exact window
sum's), says so on stderr when it had to compile, and returns the time it took. The
cache lives beside this file, or, when that folder is not writable (a read-only install),
under ``$XDG_CACHE_HOME/ntuhr/numba`` (``NUMBA_CACHE_DIR`` set by the user wins).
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

BIG = np.float32(1e6)  # cost of an impossible candidate (same as matching._BIG)


@njit(cache=True, fastmath=True)
def _raw_row(fl, fr_rev, y, dmin, nd, a, tc, tg, border, out):
    """Raw costs of row y into out (W, nd): truncated colour + gradient differences of left
    (y, x) and right (y, x - d), d = dmin + k; matches outside the right image cost border.

    fr_rev holds the right planes reversed along x, so that the right pixels x - d of one
    left pixel lie in ascending order of k: each column's loop runs over contiguous slices
    and vectorises."""
    w = fl.shape[2]
    mix = (np.float32(1.0) - a) / np.float32(3.0)
    for x in range(w):
        o = out[x]
        n = min(max(x - dmin + 1, 0), nd)  # the disparities d <= x
        base = w - 1 - x + dmin  # fr_rev[., base + k] = fr[., x - dmin - k]
        l0, l1, l2, l3 = fl[0, y, x], fl[1, y, x], fl[2, y, x], fl[3, y, x]
        r0, r1 = fr_rev[0, y, base:base + n], fr_rev[1, y, base:base + n]
        r2, r3 = fr_rev[2, y, base:base + n], fr_rev[3, y, base:base + n]
        for k in range(n):
            c = (abs(l0 - r0[k]) + abs(l1 - r1[k]) + abs(l2 - r2[k])) * mix
            c = min(c, tc)
            g = min(abs(l3 - r3[k]), tg)
            o[k] = g * a + c
        o[n:] = border


@njit(cache=True, inline="always")
def _subpixel(c0, cm, cp, equiangular):
    """Offset [px] of the minimum through the costs at d - 1, d, d + 1: an equiangular (V)
    or a parabolic fit, within +-0.5 (0 when the fit is flat)."""
    if equiangular:
        den = np.float32(2.0) * (max(cm, cp) - c0)
    else:
        den = np.float32(2.0) * (cm - np.float32(2.0) * c0 + cp)
    if den > 1e-9:
        return min(max((cm - cp) / den, np.float32(-0.5)), np.float32(0.5))
    return np.float32(0.0)


_BLOCK = 8  # rows of the downward sums the upward sweep holds in cache at a time


@njit(cache=True, fastmath=True, inline="always")
def _down_step(prev_y, e, link, cur_y):
    """One row of the downward column recursion: cur = prev * link + e, all (W, nd)."""
    w, nd = e.shape
    for x in range(w):
        lk = link[x]
        prev, cur, ex = prev_y[x], cur_y[x], e[x]
        for k in range(nd):
            cur[k] = prev[k] * lk + ex[k]


@njit(cache=True, fastmath=True, inline="always")
def _first_min(c, n):
    """The minimum of c[:n] and its first index. Eight running minima, so that the loop is
    not one chain of dependent comparisons (a minimum is exact in any order)."""
    m = n - n % 8
    if m:
        b0, b1, b2, b3, b4, b5, b6, b7 = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
        for k in range(8, m, 8):
            b0, b1, b2, b3 = min(b0, c[k]), min(b1, c[k + 1]), min(b2, c[k + 2]), min(b3, c[k + 3])
            b4, b5, b6, b7 = min(b4, c[k + 4]), min(b5, c[k + 5]), min(b6, c[k + 6]), min(b7, c[k + 7])
        b = min(min(min(b0, b1), min(b2, b3)), min(min(b4, b5), min(b6, b7)))
    else:
        b = c[0]
    for k in range(m, n):
        b = min(b, c[k])
    k = 0
    while c[k] != b:
        k += 1
    return b, k


@njit(cache=True, fastmath=True, nogil=True)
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

    Rows are held as (W, nd) slabs: a column's disparities are contiguous, so every step of
    the column and the row recursions is a vector operation over k (the row recursion runs
    along x, and with the disparities of a column in one cache line it needs no strided
    access), and the winner search is a reduction over one contiguous slice.
    """
    nch, h, w = fl.shape
    fr_rev = np.ascontiguousarray(fr[:, :, ::-1])
    # The downward sums are needed again, bottom row first, by the upward sweep. Kept for
    # the whole image they would be an (H, W, nd) array (20 MB at 320x240x64) written once
    # and read once from memory, the kernel's largest cost; instead the downward pass keeps
    # only each block's last row (ck), and the upward pass recomputes a block of _BLOCK rows
    # (raw costs and downward sums, the same operations, so the same values) into buffers
    # that stay in cache, then sweeps up through it.
    nb = (h + _BLOCK - 1) // _BLOCK
    eb = np.empty((_BLOCK, w, nd), np.float32)  # raw costs of the block's rows
    db = np.empty((_BLOCK, w, nd), np.float32)  # downward sums of the block's rows
    ck = np.empty((max(nb - 1, 1), w, nd), np.float32)  # downward sums, each block's last row
    for y in range(h):
        j = y % _BLOCK
        _raw_row(fl, fr_rev, y, dmin, nd, a, tc, tg, border, eb[j])
        if y == 0:
            db[0] = eb[0]
        else:
            _down_step(db[(y - 1) % _BLOCK], eb[j], av[y], db[j])
        if j == _BLOCK - 1 and y // _BLOCK < nb - 1:
            ck[y // _BLOCK] = db[j]
    up = np.empty((w, nd), np.float32)  # the upward sweep's running sums, one row
    row = np.empty((w, nd), np.float32)  # the column-aggregated row (then its right-to-left sums)
    fwd = np.empty((w, nd), np.float32)  # its left-to-right sums, then the final costs
    disp = np.empty((h, w), np.float32)
    best_out = np.empty((h, w), np.float32)
    not_unique = np.zeros((h, w), np.bool_)
    disp_r = np.zeros((h, w), np.float32)
    best_r = np.empty(w, np.float32)  # the right view's running minimum, reversed along x
    arg_r = np.zeros(w, np.float32)  # its disparity, reversed along x
    ncand = cand.shape[2]
    one = np.float32(1.0)
    for blk in range(nb - 1, -1, -1):
        y0 = blk * _BLOCK
        y1 = min(y0 + _BLOCK, h)
        if blk < nb - 1:  # the last block is still in the buffers from the downward pass
            for y in range(y0, y1):
                j = y - y0
                _raw_row(fl, fr_rev, y, dmin, nd, a, tc, tg, border, eb[j])
                if y == 0:
                    db[0] = eb[0]
                else:
                    _down_step(ck[blk - 1] if j == 0 else db[j - 1], eb[j], av[y], db[j])
        for y in range(y1 - 1, y0 - 1, -1):
            e, cd_y = eb[y - y0], db[y - y0]
            # finish the column recursion of row y
            nv = inv_nv[y]
            if y == h - 1:
                for x in range(w):
                    nvx = nv[x]
                    cd, ux, rx, ex = cd_y[x], up[x], row[x], e[x]
                    for k in range(nd):
                        ux[k] = ex[k]
                        rx[k] = cd[k] * nvx
            else:
                link = av[y + 1]
                for x in range(w):
                    lk, nvx = link[x], nv[x]
                    cd, ux, rx, ex = cd_y[x], up[x], row[x], e[x]
                    for k in range(nd):
                        t = ux[k] * lk
                        ux[k] = ex[k] + t
                        rx[k] = (cd[k] + t) * nvx
            # the row recursion, left to right then right to left
            lh = ah[y]
            fwd[0] = row[0]
            for x in range(1, w):
                lx = lh[x]
                fp, fc, rc = fwd[x - 1], fwd[x], row[x]
                for k in range(nd):
                    fc[k] = fp[k] * lx + rc[k]
            for x in range(w - 2, -1, -1):
                lx = lh[x + 1]
                rn, rc, fc = row[x + 1], row[x], fwd[x]
                for k in range(nd):
                    t = rn[k] * lx
                    rc[k] += t
                    fc[k] += t
            nh = inv_nh[y]
            for x in range(w):
                fc = fwd[x]
                n = min(max(x - dmin + 1, 0), nd)  # column x admits d <= x only
                nhx = nh[x]
                for k in range(n):
                    fc[k] *= nhx
                fc[n:] = BIG
                # the winner: the smallest k of the minimum
                if ncand == 0:
                    b, ab = _first_min(fc, nd)
                else:
                    b = BIG
                    ab = 0
                    for j in range(ncand):
                        k = cand[y, x, j] - dmin
                        if k >= 0 and k < nd and (fc[k] < b or (fc[k] == b and k < ab)):
                            b = fc[k]
                            ab = k
                if uniqueness > 0:
                    second = BIG
                    for k in range(nd):
                        if abs(k - ab) > 1:
                            second = min(second, fc[k])
                    not_unique[y, x] = second < BIG and b >= second * (one - uniqueness)
                best_out[y, x] = b
                dv = np.float32(dmin + ab)
                if subpixel and ab > 0 and ab < nd - 1:
                    cm = fc[ab - 1]
                    cp = fc[ab + 1]
                    if cm < BIG and cp < BIG:
                        dv += _subpixel(b, cm, cp, equiangular)
                disp[y, x] = dv
            if want_right:
                # right pixel xr = x - d gets C(x, d); reversed, xr runs up with k, and x
                # ascending offers each xr its disparities in ascending order: a strict <
                # keeps the smaller d, as a search over d would. (A pass of its own: inside
                # the winners' loop it made that loop slower.)
                best_r[:] = BIG
                arg_r[:] = 0
                for x in range(w):
                    fc = fwd[x]
                    n = min(max(x - dmin + 1, 0), nd)
                    base = w - 1 - x + dmin
                    br, dr = best_r[base:base + n], arg_r[base:base + n]
                    for k in range(n):
                        v = fc[k]
                        if v < br[k]:
                            br[k] = v
                            dr[k] = np.float32(dmin + k)
                out_r = disp_r[y]
                for xr in range(w):
                    out_r[xr] = arg_r[w - 1 - xr]
    return disp, best_out, not_unique, disp_r


@njit(cache=True, inline="always")
def _inv_sweep_of_ones(links, buf, out):
    """out[i] = 1 / (two-sided recursion of ones along a line with links[i] between i-1, i)."""
    n = links.shape[0]
    buf[0] = 1.0
    for i in range(1, n):
        buf[i] = buf[i - 1] * links[i] + np.float32(1.0)
    back = np.float32(1.0)
    out[n - 1] = np.float32(1.0) / buf[n - 1]
    for i in range(n - 2, -1, -1):
        t = back * links[i + 1]
        back = np.float32(1.0) + t
        out[i] = np.float32(1.0) / (buf[i] + t)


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
    # the columns' sweeps, all columns at once row by row (contiguous; the same operations
    # as _inv_sweep_of_ones down each column)
    one = np.float32(1.0)
    down = np.empty((h, w), np.float32)
    down[0] = one
    for y in range(1, h):
        for x in range(w):
            down[y, x] = down[y - 1, x] * av[y, x] + one
    back = np.ones(w, np.float32)
    for x in range(w):
        inv_nv[h - 1, x] = one / down[h - 1, x]
    for y in range(h - 2, -1, -1):
        for x in range(w):
            t = back[x] * av[y + 1, x]
            back[x] = one + t
            inv_nv[y, x] = one / (down[y, x] + t)
    buf = np.empty(w, np.float32)
    for y in range(h):
        _inv_sweep_of_ones(ah[y], buf, inv_nh[y])
    return av, ah, inv_nv, inv_nh


@njit(cache=True, fastmath=True)
def _window_weights(ycc, y, half, inv_gc, out):
    """out (2h+1, W, 2h+1): exp(-|c(q) - c(p)|_2 / gamma_c) for p = (y, x) and every q of its
    window (coordinates clamped to the image: edge replication)."""
    h, w, _ = ycc.shape
    for i in range(2 * half + 1):
        qy = min(max(y + i - half, 0), h - 1)
        for x in range(w):
            c0, c1, c2 = ycc[y, x, 0], ycc[y, x, 1], ycc[y, x, 2]
            o = out[i, x]
            for j in range(2 * half + 1):
                qx = min(max(x + j - half, 0), w - 1)
                d0 = ycc[qy, qx, 0] - c0
                d1 = ycc[qy, qx, 1] - c1
                d2 = ycc[qy, qx, 2] - c2
                o[j] = np.exp(-math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) * inv_gc)


@njit(cache=True, fastmath=True)
def _window_cost(fl, fr, wl, wr, sp, y, x, d, half, a, tc, tg, border):
    """Yoon-Kweon aggregated cost of left (y, x) at disparity d: the raw costs of its window,
    weighted by both views' colour weights and the spatial term (sp), normalised."""
    nch, h, w = fl.shape
    xr = max(x - d, 0)
    mix = (np.float32(1.0) - a) / np.float32(3.0)
    num = np.float32(0.0)
    den = np.float32(0.0)
    for i in range(2 * half + 1):
        qy = min(max(y + i - half, 0), h - 1)
        wli, wri, spi = wl[i, x], wr[i, xr], sp[i]
        for j in range(2 * half + 1):
            qx = min(max(x + j - half, 0), w - 1)
            q2 = qx - d
            if q2 < 0:
                e = border
            else:
                c = (abs(fl[0, qy, qx] - fr[0, qy, q2]) + abs(fl[1, qy, qx] - fr[1, qy, q2])
                     + abs(fl[2, qy, qx] - fr[2, qy, q2])) * mix
                e = min(abs(fl[3, qy, qx] - fr[3, qy, q2]), tg) * a + min(c, tc)
            wgt = wli[j] * wri[j] * spi[j]
            num += wgt * e
            den += wgt
    return num / den


@njit(cache=True)
def asw_at_candidates(ycc_l, ycc_r, fl, fr, cand, dmin, nd, half, inv_gc, sp, a, tc, tg, border,
                      uniqueness, subpixel, equiangular):
    """The exact support-weight sum (Yoon & Kweon) evaluated only where it decides: at each
    pixel's candidate disparities (cand (H, W, K), -1 = none), then at the winner's two
    neighbours for the sub-pixel fit. Returns disp (H, W) float32 [px], the winner's cost
    and the uniqueness failures (against the best candidate more than 1 px away)."""
    h, w, _ = ycc_l.shape
    n = 2 * half + 1
    wl = np.empty((n, w, n), np.float32)
    wr = np.empty((n, w, n), np.float32)
    disp = np.zeros((h, w), np.float32)
    best_out = np.full((h, w), BIG, np.float32)
    not_unique = np.zeros((h, w), np.bool_)
    ncand = cand.shape[2]
    costs = np.empty(ncand, np.float32)
    for y in range(h):
        _window_weights(ycc_l, y, half, inv_gc, wl)
        _window_weights(ycc_r, y, half, inv_gc, wr)
        for x in range(w):
            best = BIG
            arg = -1
            for j in range(ncand):
                d = cand[y, x, j]
                costs[j] = BIG
                if d < dmin or d > x or d >= dmin + nd:
                    continue
                c = _window_cost(fl, fr, wl, wr, sp, y, x, d, half, a, tc, tg, border)
                costs[j] = c
                if c < best or (c == best and d < arg):
                    best = c
                    arg = d
            if arg < 0:
                continue
            best_out[y, x] = best
            if uniqueness > 0:
                second = BIG
                for j in range(ncand):
                    if abs(cand[y, x, j] - arg) > 1 and costs[j] < second:
                        second = costs[j]
                not_unique[y, x] = second < BIG and best >= second * (np.float32(1.0) - uniqueness)
            dv = np.float32(arg)
            if subpixel and arg - 1 >= dmin and arg + 1 < dmin + nd and arg + 1 <= x:
                cm = _window_cost(fl, fr, wl, wr, sp, y, x, arg - 1, half, a, tc, tg, border)
                cp = _window_cost(fl, fr, wl, wr, sp, y, x, arg + 1, half, a, tc, tg, border)
                dv += _subpixel(best, cm, cp, equiangular)
            disp[y, x] = dv
    return disp, best_out, not_unique


@njit(cache=True, fastmath=True)
def _row_weights(pad, y, half, inv_gc, sp, out):
    """out (n, W, n), n = 2 half + 1: ``sp[i, j] exp(-|c(q) - c(p)|_2 / gamma_c)`` for
    p = (y, x) and q its window pixel (i, j); ``pad`` is the (H + 2 half, W + 2 half, 3)
    image with its edges replicated."""
    n = 2 * half + 1
    w = pad.shape[1] - 2 * half
    for i in range(n):
        for x in range(w):
            c0, c1, c2 = pad[y + half, x + half, 0], pad[y + half, x + half, 1], pad[y + half, x + half, 2]
            o = out[i, x]
            q = pad[y + i]
            s = sp[i]
            for j in range(n):
                d0 = q[x + j, 0] - c0
                d1 = q[x + j, 1] - c1
                d2 = q[x + j, 2] - c2
                o[j] = s[j] * np.exp(-math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) * inv_gc)


@njit(cache=True, fastmath=True)
def report_costs(pad_l, pad_r, raw, cand, dmin, half, inv_gc, sp):
    """The report's colour-weighted correspondence (Yoon & Kweon's window sum) at each
    pixel's candidate disparities.

    pad_l, pad_r : (H + 2 half, W + 2 half, 3) float32 YCC of the pair, edges replicated.
    raw : (D, H + 2 half, W + 2 half) float32 raw costs of left pixel q at disparity
    dmin + k, edge-replicated like the images. cand : (H, W, K) int32 disparities (out of
    range or > x: impossible). sp : (n, n) spatial weights. Returns (H, W, K) float32:
    ``sum w_l(p, q) w_r(p - d, q - d) e(q, d) / sum w_l w_r`` over the window pixels q whose
    match q - d lies inside the right image (BIG where the candidate is impossible)."""
    h, w, ncand = cand.shape
    nd = raw.shape[0]
    n = 2 * half + 1
    ones = np.ones((n, n), np.float32)
    wl = np.empty((n, w, n), np.float32)
    wr = np.empty((n, w, n), np.float32)
    out = np.full((h, w, ncand), BIG, np.float32)
    for y in range(h):
        _row_weights(pad_l, y, half, inv_gc, sp, wl)
        _row_weights(pad_r, y, half, inv_gc, ones, wr)
        for x in range(w):
            for k in range(ncand):
                d = cand[y, x, k]
                di = d - dmin
                if di < 0 or di >= nd or d > x:
                    continue
                xr = x - d
                j0 = max(0, half - xr)  # window pixels matched left of the right image: no support
                num = np.float32(0.0)
                den = np.float32(0.0)
                for i in range(n):
                    a = wl[i, x]
                    b = wr[i, xr]
                    e = raw[di, y + i]
                    for j in range(j0, n):
                        wgt = a[j] * b[j]
                        num += wgt * e[x + j]
                        den += wgt
                out[y, x, k] = num / den
    return out


@njit(cache=True, inline="always")
def _crosses(x1, d1, x2, d2):
    """Matches (x1, d1) and (x2, d2) of one row cross (the ordering constraint)."""
    if x1 < x2:
        return x1 - d1 > x2 - d2 + 1
    return x2 - d2 > x1 - d1 + 1


@njit(cache=True)
def report_select(costs, cand, span):
    """Winners under the ordering constraint, then the uniqueness constraint one-to-one.

    costs, cand : (H, W, K). Each pixel first takes its cheapest candidate. The ordering
    constraint (``span`` > 0) then acts on the choice: a pixel whose match crosses the match
    of a cheaper pixel within ``span`` px on its row (x1 < x2 cross when
    x1 - d1 > x2 - d2 + 1) takes its cheapest candidate that crosses none of them, and is
    flagged when it has none. Last, each right pixel is the match of at most one left
    pixel: of the left pixels claiming it the cheapest keeps it, the others are flagged.
    Returns disparity (H, W) int32 (-1 = no candidate), its cost and the flags (H, W) bool."""
    h, w, ncand = cand.shape
    disp = np.full((h, w), -1, np.int32)
    best = np.full((h, w), BIG, np.float32)
    bad = np.zeros((h, w), np.bool_)
    owner = np.empty(w, np.int32)
    first = np.empty(w, np.int32)
    first_c = np.empty(w, np.float32)
    for y in range(h):
        for x in range(w):
            for k in range(ncand):
                c = costs[y, x, k]
                if c < best[y, x]:
                    best[y, x] = c
                    disp[y, x] = cand[y, x, k]
        if span > 0:
            first[:] = disp[y]
            first_c[:] = best[y]
            for x in range(w):
                if first[x] < 0:
                    continue
                crossed = False
                for x1 in range(max(0, x - span), min(w, x + span + 1)):
                    if x1 != x and first[x1] >= 0 and first_c[x1] < first_c[x] \
                            and _crosses(x1, first[x1], x, first[x]):
                        crossed = True
                        break
                if not crossed:
                    continue
                pick = -1
                pick_c = BIG
                for k in range(ncand):
                    c = costs[y, x, k]
                    if c >= pick_c:
                        continue
                    d = cand[y, x, k]
                    ok = True
                    for x1 in range(max(0, x - span), min(w, x + span + 1)):
                        if x1 != x and first[x1] >= 0 and first_c[x1] < first_c[x] \
                                and _crosses(x1, first[x1], x, d):
                            ok = False
                            break
                    if ok:
                        pick = d
                        pick_c = c
                if pick >= 0:
                    disp[y, x] = pick
                    best[y, x] = pick_c
                else:
                    bad[y, x] = True
        owner[:] = -1
        for x in range(w):
            d = disp[y, x]
            if d < 0 or bad[y, x]:
                continue
            xr = x - d
            o = owner[xr]
            if o < 0:
                owner[xr] = x
            elif best[y, x] < best[y, o]:
                bad[y, o] = True
                owner[xr] = x
            else:
                bad[y, x] = True
    return disp, best, bad


@njit(cache=True)
def lr_check(disp_l, disp_r, tolerance):
    """Bool (H, W): left pixels whose match x - d lies outside the right image or whose
    right-view disparity there differs by more than ``tolerance`` [px] (NaN fails)."""
    h, w = disp_l.shape
    bad = np.ones((h, w), np.bool_)
    for y in range(h):
        for x in range(w):
            d = disp_l[y, x]
            if not np.isfinite(d):
                continue
            xr = int(np.rint(x - d))
            if 0 <= xr < w and abs(d - disp_r[y, xr]) <= tolerance:
                bad[y, x] = False
    return bad


@njit(cache=True)
def fill_scanlines(disp, invalid):
    """Each invalid run of a row takes the smaller (background) of its two valid neighbours
    on the row, or the one it has at a border; rows with no valid pixel stay NaN."""
    h, w = disp.shape
    out = np.empty((h, w), np.float32)
    for y in range(h):
        last = np.float32(np.nan)  # the valid value left of the current run
        x = 0
        while x < w:
            if not invalid[y, x]:
                out[y, x] = disp[y, x]
                last = disp[y, x]
                x += 1
                continue
            end = x
            while end < w and invalid[y, end]:
                end += 1
            nxt = disp[y, end] if end < w else np.float32(np.nan)
            if np.isnan(last):
                v = nxt
            elif np.isnan(nxt):
                v = last
            else:
                v = min(last, nxt)
            for i in range(x, end):
                out[y, i] = v
            x = end
    return out


@njit(cache=True)
def photo_chroma_fail(yl, yr, disp, photometric, chromatic):
    """Matched pixels whose (blurred) luma differ by more than ``photometric`` or chroma by
    more than ``chromatic`` (0 = that test off). yl, yr (H, W, 3) Y, Cb, Cr."""
    h, w = disp.shape
    bad = np.zeros((h, w), np.bool_)
    for y in range(h):
        for x in range(w):
            xr = min(max(int(np.rint(x - disp[y, x])), 0), w - 1)
            if photometric > 0 and abs(yl[y, x, 0] - yr[y, xr, 0]) > photometric:
                bad[y, x] = True
            elif chromatic > 0:
                db = yl[y, x, 1] - yr[y, xr, 1]
                dr = yl[y, x, 2] - yr[y, xr, 2]
                bad[y, x] = math.sqrt(db * db + dr * dr) > chromatic
    return bad


@njit(cache=True)
def ordering_check(disp, cost, span):
    """Pixels of crossing match pairs on a row: x1 < x2 <= x1 + span cross when
    x1 - d1 > x2 - d2 + 1; of each pair the one with the larger cost is flagged."""
    h, w = disp.shape
    bad = np.zeros((h, w), np.bool_)
    for y in range(h):
        for x in range(w):
            m1 = x - disp[y, x]
            for j in range(1, min(span, w - 1) + 1):
                x2 = x + j
                if x2 >= w:
                    break
                if m1 > x2 - disp[y, x2] + 1.0:
                    if cost[y, x] > cost[y, x2]:
                        bad[y, x] = True
                    else:
                        bad[y, x2] = True
    return bad


def ensure_compiled(group: str = "matcher") -> float:
    """Compile (or load from the cache) a group of kernels on tiny inputs; return the seconds.

    Groups: ``"matcher"`` (the default pipeline: recursive aggregation, checks, filling),
    ``"wus"`` (the winner-update search), ``"exact"`` (the support-weight window sum at
    candidates), ``"report"`` (the report-mode matcher, :mod:`ntuhr_vision.report_asw`). The first call for a group in a process does the work; when numba had to
    compile (nothing cached yet, or the code changed) one line on stderr says so and how
    long it took.
    """
    if group in _ready:
        return 0.0
    t0 = time.perf_counter()
    from ntuhr_vision import matching  # noqa: F401  (imports the kernel-defining modules)

    kernels, warm = _GROUPS[group]
    _ready.add(group)  # first: a warm-up may call back into ensure_compiled(group)
    warm()
    dt = time.perf_counter() - t0
    misses = sum(sum(f.stats.cache_misses.values()) for f in kernels)
    if misses:
        where = os.environ.get("NUMBA_CACHE_DIR") or str(Path(__file__).resolve().parent / "__pycache__")
        print(f"ntuhr_vision: compiled {misses} {group} kernels with numba in {dt:.1f} s "
              f"(cached in {where}; later runs load them)", file=sys.stderr, flush=True)
    return dt


def _warm_matcher() -> None:
    rng = np.random.default_rng(0)
    fl = rng.random((4, 6, 9), dtype=np.float32)
    ycc = rng.random((6, 9, 3), dtype=np.float32)
    av, ah, nv, nh = recursive_links(ycc, np.float32(0.9), np.float32(0.1))
    for cand in (np.zeros((6, 9, 0), np.int32), np.zeros((6, 9, 2), np.int32)):
        aggregate_wta(fl, fl, 0, 4, np.float32(0.9), np.float32(0.7), np.float32(2.0), np.float32(2.5),
                      av, nv, ah, nh, cand, np.float32(0.1), True, True, True)
    d = np.array([[1.0, np.nan, 2.0, 0.5]], np.float32)
    lr_check(d, d, 1.0)
    fill_scanlines(d, np.isnan(d))
    photo_chroma_fail(np.zeros((1, 4, 3), np.float32), np.zeros((1, 4, 3), np.float32), d, 60.0, 40.0)
    ordering_check(d, d, 4)


def _warm_exact() -> None:
    rng = np.random.default_rng(0)
    ycc = rng.random((5, 7, 3), dtype=np.float32)
    feat = rng.random((4, 5, 7), dtype=np.float32)
    asw_at_candidates(ycc, ycc, feat, feat, np.zeros((5, 7, 2), np.int32), 0, 3, 1, np.float32(0.1),
                      np.ones((3, 3), np.float32), np.float32(0.9), np.float32(0.7), np.float32(2.0),
                      np.float32(2.5), np.float32(0.1), True, True)


_ready: set[str] = set()
#: group -> (its dispatchers, a warm-up calling each on tiny inputs); ntuhr_vision.wus adds "wus"
_GROUPS: dict = {
    "matcher": ([aggregate_wta, recursive_links, lr_check, fill_scanlines, photo_chroma_fail,
                 ordering_check], _warm_matcher),
    "exact": ([asw_at_candidates], _warm_exact),
}
