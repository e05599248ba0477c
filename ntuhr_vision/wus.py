"""The winner-update strategy (WUS) of the report's multilevel search (section 3, Fig. 8).

Chen, Hung and Fuh, "Fast block matching algorithm based on the winner-update strategy"
(IEEE TIP 10(8), 2001): for a block of side ``b = 2**levels`` the sum of absolute
differences over the block is bounded from below by the same sum over a pyramid of cell
sums, level by level, because ``sum |a - b| >= |sum a - sum b|`` over every cell:

    SAD_L <= SAD_{L-1} <= ... <= SAD_0 = the full-resolution block cost,

where level l splits the block into cells of side ``2**l`` and compares their sums. Every
candidate disparity starts with its coarsest bound (one cell); the candidate with the
smallest bound so far -- the *winner* -- is refined one level, until the winner is a
complete (level 0) cost: no other candidate can beat it, as each one's true cost is at
least its bound. Taking that winner out and going on gives the next best, so the
``k`` best disparities come out in exact order of the full-resolution cost (ties go to the
smaller disparity, as in an exhaustive ``argsort``), having evaluated the full cost of only
a fraction of the candidates (:attr:`WusResult.search_fraction`).

The report uses the search to *select* candidates that the colour-weighted correspondence
then decides among: :func:`ntuhr_vision.matching.compute_disparity` with ``search="wus"``
passes these ``k`` disparities to its support-weight aggregation.

The cost is on integer YCrCb (all three channels), the block centred on the pixel
(rows and columns ``-b/2 .. b/2 - 1``), the images extended by edge replication; a pixel at
column x admits disparities ``d <= x`` only (the match must lie inside the right image).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from ntuhr_vision import compiled
from ntuhr_vision.errors import InvalidImageError, VisionConfigError


@dataclass(frozen=True)
class WusResult:
    """Candidates of every pixel, best first.

    disparities : (H, W, k) int32 [px], -1 where the pixel has fewer admissible disparities.
    costs : (H, W, k) int64 block SAD of each candidate (sum over the block and channels).
    full_evaluations : number of full-resolution block costs computed.
    search_fraction : full_evaluations / (H W num_disparities); 1 for an exhaustive search.
    """

    disparities: np.ndarray
    costs: np.ndarray
    full_evaluations: int
    search_fraction: float


@njit(cache=True, inline="always")
def _bound(cl, cr, lev, b, r0, c0, c1):
    """Lower bound of level ``lev`` of the block SAD: cells of side 2**lev compared by their
    sums (``cl``, ``cr`` (levels+1, 3, H', W') cell-sum images), left block at (r0, c0),
    right block at (r0, c1); level 0 is the block SAD itself."""
    s = 1 << lev
    acc = 0
    for ch in range(3):
        for i in range(r0, r0 + b, s):
            a = cl[lev, ch, i]
            bb = cr[lev, ch, i]
            for j in range(0, b, s):
                acc += abs(a[c0 + j] - bb[c1 + j])
    return acc


DONE = np.iinfo(np.int64).max  # the bound of a candidate already taken out


@njit(cache=True)
def _wus_kernel(cl, cr, pad_top, pad_left, h, w, dmin, nd, levels, k):
    b = 1 << levels
    cand = np.full((h, w, k), -1, np.int32)
    cost = np.zeros((h, w, k), np.int64)
    bnd = np.empty(nd, np.int64)
    lev = np.empty(nd, np.int64)
    evals = 0
    for y in range(h):
        r0 = y + pad_top - b // 2
        top_l = cl[levels, :, r0]  # (3, W') the coarsest level: one cell per block
        top_r = cr[levels, :, r0]
        for x in range(w):
            c0 = x + pad_left - b // 2
            m = min(nd, x - dmin + 1)  # admissible: d = dmin + j <= x
            if m <= 0:
                continue
            for j in range(m):
                c1 = c0 - dmin - j
                bnd[j] = (abs(top_l[0, c0] - top_r[0, c1]) + abs(top_l[1, c0] - top_r[1, c1])
                          + abs(top_l[2, c0] - top_r[2, c1]))
                lev[j] = levels
            if levels == 0:
                evals += m
            found = 0
            while found < k and found < m:
                # the winner: smallest bound, then smallest disparity (a min reduction, then
                # its first index; taken-out candidates hold DONE)
                b_min = bnd[0]
                for j in range(1, m):
                    b_min = min(b_min, bnd[j])
                jb = 0
                while bnd[jb] != b_min:
                    jb += 1
                if lev[jb] == 0:  # complete: nothing left can beat it
                    cand[y, x, found] = dmin + jb
                    cost[y, x, found] = b_min
                    bnd[jb] = DONE
                    found += 1
                else:
                    lev[jb] -= 1
                    bnd[jb] = _bound(cl, cr, lev[jb], b, r0, c0, c0 - dmin - jb)
                    if lev[jb] == 0:
                        evals += 1
    return cand, cost, evals


def cell_sums(rgb: np.ndarray, levels: int, pad: tuple[int, int, int, int]) -> np.ndarray:
    """(levels+1, 3, H', W') int32: level l holds, at every (row, column), the sum of the
    YCrCb values of the 2**l x 2**l cell whose top-left corner it is (level 0 = the pixels);
    the image extended by edge replication by ``pad`` = (top, bottom, left, right)."""
    top, bottom, left, right = pad
    ycc = cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb)
    ycc = cv2.copyMakeBorder(ycc, top, bottom, left, right, cv2.BORDER_REPLICATE)
    planes = np.ascontiguousarray(ycc.transpose(2, 0, 1)).astype(np.int32)
    out = np.zeros((levels + 1,) + planes.shape, np.int32)
    out[0] = planes
    for lev in range(1, levels + 1):
        half = 1 << (lev - 1)  # a cell of 2**lev is four cells of 2**(lev-1)
        prev = out[lev - 1]
        out[lev, :, :-half, :-half] = (prev[:, :-half, :-half] + prev[:, half:, :-half]
                                       + prev[:, :-half, half:] + prev[:, half:, half:])
    return out


def wus_padding(levels: int, max_disparity: int) -> tuple[int, int, int, int]:
    """(top, bottom, left, right) padding that keeps every block of every disparity inside."""
    b = 1 << levels
    return b, b, max_disparity + b, b


def wus_candidates(rgb_l: np.ndarray, rgb_r: np.ndarray, min_disparity: int, num_disparities: int,
                   levels: int, k: int) -> WusResult:
    """The ``k`` best disparities of every left pixel by block SAD, found by winner update.

    rgb_l, rgb_r : (H, W, 3) uint8 rectified pair; disparities ``min_disparity ..
    min_disparity + num_disparities - 1`` [px]; block side ``2**levels`` [px].
    """
    if rgb_l.shape != rgb_r.shape or rgb_l.ndim != 3 or rgb_l.shape[2] != 3 or rgb_l.dtype != np.uint8:
        raise InvalidImageError(f"need two (H, W, 3) uint8 images of one size, got {rgb_l.shape} "
                                f"{rgb_l.dtype} and {rgb_r.shape} {rgb_r.dtype}")
    if not 0 <= levels <= 4:
        raise VisionConfigError(f"levels {levels} must lie in 0..4")
    if not (1 <= k and num_disparities >= 1 and min_disparity >= 0):
        raise VisionConfigError(f"k {k}, num_disparities {num_disparities}, min_disparity {min_disparity}: "
                          "need k >= 1, num_disparities >= 1, min_disparity >= 0")
    compiled.ensure_compiled("wus")
    h, w = rgb_l.shape[:2]
    pad = wus_padding(levels, min_disparity + num_disparities - 1)
    cl, cr = cell_sums(rgb_l, levels, pad), cell_sums(rgb_r, levels, pad)
    cand, cost, evals = _wus_kernel(cl, cr, pad[0], pad[2], h, w, int(min_disparity),
                                    int(num_disparities), int(levels), int(k))
    return WusResult(cand, cost, int(evals), float(evals) / float(h * w * num_disparities))


def _warm() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (8, 12, 3), dtype=np.uint8)
    wus_candidates(img, img, 0, 4, 1, 2)


compiled._GROUPS["wus"] = ([_wus_kernel], _warm)
