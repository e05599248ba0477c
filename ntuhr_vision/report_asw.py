"""The report's colour-weighted correspondence as section 3 writes it (``method="report"``).

The adapted default (:mod:`ntuhr_vision.matching`, ``method="asw"``) approximates the
report's matcher for speed; this module is the report's own, for comparison (docs/report.md):

1. **Raw cost**: the truncated sum of absolute YCC differences,
   ``e = min(|dY| + |dCb| + |dCr|, report_tau)``: luma (photometric) and chroma (chromatic)
   with equal weight, no gradient term.
2. **Colour-weighted correspondence** (Yoon & Kweon 2006): a square support window of
   ``window`` px at 320 px image width (the report's 32x32 at 320x240, odd so that it has a
   centre: 33), scaled with the image width (39 px on Tsukuba's 384, 45 on Venus's 434),
   weights ``exp(-|dc|_2 / gamma_c)`` (gamma = 10, YCC) in both views times the spatial
   proximity ``exp(-2 |dq| / gamma_p)`` (gamma_p scaled with the window).
3. **Candidates**: every disparity (``search="full"``) or the winner-update search's
   ``candidates`` best by block SAD (``search="wus"``, Fig. 8's multilevel images,
   :mod:`ntuhr_vision.wus`); the colour-weighted cost decides among them.
4. **Constraints** on the winners: ordering as a constraint of the choice (a pixel takes
   its cheapest candidate that does not cross an accepted match within ``ordering_span``
   px to its left), uniqueness one-to-one (a right pixel is the match of at most one left
   pixel, the cheapest), the photometric (|dY|) and chromatic (chroma distance) limits
   between the matched pixels. Pixels failing one are :data:`~ntuhr_vision.matching.MISMATCHED`.
5. Integer winners (``report_subpixel`` adds the fit), then the same left-band rule,
   filling and median as the default (so that every pixel has an estimate to score).

The heavy loops are :func:`ntuhr_vision.compiled.report_costs` and
:func:`~ntuhr_vision.compiled.report_select` (numba).
"""

from __future__ import annotations

import cv2
import numpy as np

from ntuhr_vision import compiled
from ntuhr_vision.wus import wus_candidates

REFERENCE_WIDTH = 320  #: image width [px] at which ``window`` and ``gamma_p`` are given


def scaled_window(window: int, width: int) -> int:
    """Odd support side [px] for an image ``width`` px wide: ``window`` at 320 px, scaled."""
    half = max(1, int(round((window // 2) * width / REFERENCE_WIDTH)))
    return 2 * half + 1


def _raw_volume(ycc_l: np.ndarray, ycc_r: np.ndarray, dmin: int, nd: int, tau: float,
                half: int) -> np.ndarray:
    """(nd, H + 2 half, W + 2 half) float32: ``min(sum |ycc_l(x) - ycc_r(x - d)|, tau)``,
    tau where x - d leaves the right image, edges replicated by ``half``."""
    h, w = ycc_l.shape[:2]
    vol = np.full((nd, h + 2 * half, w + 2 * half), np.float32(tau), np.float32)
    ones = np.ones((1, 3), np.float32)
    for k in range(nd):
        d = dmin + k
        if d >= w:
            break
        plane = np.full((h, w), np.float32(tau), np.float32)
        plane[:, d:] = cv2.min(cv2.transform(cv2.absdiff(ycc_l[:, d:], ycc_r[:, : w - d]), ones), float(tau))
        vol[k] = cv2.copyMakeBorder(plane, half, half, half, half, cv2.BORDER_REPLICATE)
    return vol


def match_report(rgb_l: np.ndarray, rgb_r: np.ndarray, ycc_l: np.ndarray, ycc_r: np.ndarray,
                 cfg) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Disparity (H, W) float32 of the left view, its cost, the constraint failures (bool)
    and the search fraction, with a :class:`~ntuhr_vision.matching.MatcherConfig`'s report
    fields (``window``, ``gamma_c``, ``gamma_p``, ``report_tau``, ``report_subpixel``,
    ``ordering``, ``search``, ...; the limits are applied by the caller)."""
    compiled.ensure_compiled("report")
    h, w = rgb_l.shape[:2]
    dmin, nd = int(cfg.min_disparity), int(cfg.num_disparities)
    side = scaled_window(cfg.window, w)
    half = side // 2
    gamma_p = cfg.gamma_p * side / cfg.window
    off = np.arange(-half, half + 1)
    sp = np.exp(-2.0 * np.hypot(off[:, None], off[None, :]) / gamma_p).astype(np.float32)
    pad_l = cv2.copyMakeBorder(ycc_l, half, half, half, half, cv2.BORDER_REPLICATE)
    pad_r = cv2.copyMakeBorder(ycc_r, half, half, half, half, cv2.BORDER_REPLICATE)
    raw = _raw_volume(ycc_l, ycc_r, dmin, nd, cfg.report_tau, half)
    if cfg.search == "wus":
        res = wus_candidates(rgb_l, rgb_r, dmin, nd, cfg.levels, cfg.candidates)
        cand, fraction = np.ascontiguousarray(res.disparities, np.int32), res.search_fraction
    else:
        cand = np.ascontiguousarray(np.broadcast_to(
            np.arange(dmin, dmin + nd, dtype=np.int32), (h, w, nd)))
        fraction = 1.0
    inv_gc = np.float32(1.0 / cfg.gamma_c)
    costs = compiled.report_costs(pad_l, pad_r, raw, cand, dmin, half, inv_gc, sp)
    win, cost, bad = compiled.report_select(costs, cand, int(cfg.ordering_span) if cfg.ordering else 0)
    disp = win.astype(np.float32)
    none = win < 0
    if cfg.report_subpixel:
        nb = np.stack([win - 1, win + 1], axis=2).astype(np.int32)
        if cfg.search == "full":
            # every disparity's cost is at hand
            k = np.clip(nb - dmin, 0, nd - 1)
            side_c = np.take_along_axis(costs, k, axis=2)
            side_c[(nb < dmin) | (nb >= dmin + nd)] = compiled.BIG
        else:
            side_c = compiled.report_costs(pad_l, pad_r, raw, nb, dmin, half, inv_gc, sp)
        from ntuhr_vision.matching import (
            _subpixel_delta,  # the default's fit (matching imports this module)
        )

        cm, cp = side_c[..., 0], side_c[..., 1]
        disp = disp + _subpixel_delta(cost, cm, cp, ~none & (cm < compiled.BIG) & (cp < compiled.BIG), cfg)
    disp[none] = np.nan
    bad |= none
    return disp, cost, bad, fraction


def _warm() -> None:
    rng = np.random.default_rng(0)
    pad = rng.random((7, 9, 3), dtype=np.float32)
    raw = rng.random((3, 7, 9), dtype=np.float32)
    cand = np.zeros((5, 7, 2), np.int32)
    c = compiled.report_costs(pad, pad, raw, cand, 0, 1, np.float32(0.1), np.ones((3, 3), np.float32))
    compiled.report_select(c, cand, 4)


compiled._GROUPS["report"] = ([compiled.report_costs, compiled.report_select], _warm)
