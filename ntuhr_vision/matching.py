"""Dense stereo matching: the NTUHR report's pipeline (section 3, Fig. 8), in compiled loops.

The pipeline, for a rectified pair (left is the reference view):

1. **RGB -> YCC.** Luma and the two chroma planes are matched separately (the
   *photometric* and *chromatic* terms of the raw cost), with the horizontal luma gradient
   as a third, illumination-robust term: ``e = (1 - alpha) min(|dYCC|_1 / 3, tau_color) +
   alpha min(|d grad_x Y|, tau_grad)`` (Hosni et al., "Fast cost-volume filtering", CVPR 2011).
2. **Colour-weighted correspondence (adaptive support weights).** Each cost is aggregated
   with weights from colour similarity and spatial proximity to the centre pixel (Yoon &
   Kweon, PAMI 2006; the report: 32x32 window, gamma = 10). Three aggregations:

   * ``aggregation="recursive"`` (default): a separable edge-aware recursion along rows and
     columns (Yang, "Recursive bilateral filtering", ECCV 2012): the weight of a neighbour
     is the product of ``exp(-1 / gamma_p) exp(-|dc| / gamma_c)`` links between it and the
     centre, i.e. colour similarity times spatial proximity measured along the path.
     O(N D); one compiled kernel computes the raw costs, both recursions and the winners
     (:func:`ntuhr_vision.compiled.aggregate_wta`); :class:`RecursiveFilter` is the numpy
     definition the tests hold it to.
   * ``aggregation="guided"``: the guided filter with the colour image as guide (He et al.,
     ECCV 2010; cost-volume filtering, Hosni et al., CVPR 2011), from box filters (OpenCV).
   * ``aggregation="exact"``: the Yoon-Kweon sum ``sum w(p,q) w(p_d,q_d) e(q,q_d) /
     sum w(p,q) w(p_d,q_d)`` with ``w = exp(-(|dc| / gamma_c + |dq| / gamma_p))``, looped
     over window offsets and vectorised over pixels and disparities. Tens of seconds per
     frame: the reference the approximations are judged against. With ``search="wus"``
     it is evaluated at the candidates only (compiled).
3. **Multilevel images for the winner-update strategy.** With ``search="wus"`` the
   ``candidates`` best disparities of each pixel by block SAD are found exactly from the
   lower bounds of a cell-sum pyramid (:mod:`ntuhr_vision.wus`), and the aggregated
   colour-weighted cost decides among them.
4. **Winner-takes-all** with the **uniqueness** constraint (best cost clearly below the
   best one away from it; off by default), the **photometric** and **chromatic**
   constraints (the matched pixels' luma and chroma must agree within a bound) and the
   **ordering** constraint (no two nearby matches on a scanline may cross).
5. **Left-right check.** The right view's winners are read off the left volume
   (``lr_mode="shift"``) or computed by the same pipeline on the mirrored pair
   (``"mirror"``, the right image's own weights); pixels whose two estimates disagree by
   more than ``lr_tolerance`` are labelled occluded (:data:`OCCLUDED`). Left-band pixels
   whose surface would be matched outside the right image are :data:`OUT_OF_VIEW`; small
   speckle regions leave the confident set (``raw``).
6. **Occlusion filling** with the background (smaller) of the nearest valid disparities
   on the scanline, optionally a colour-weighted median of the filled pixels
   (``wm_radius``; Hosni et al. 2013's post-processing, with the guided filter's weights
   as in Ma et al. 2013; the report mode's default), then a 5x5 median over the map
   (``median_scope="all"``) or over the filled pixels only. ``StereoResult.raw`` keeps the
   checked matches unfiltered.
7. **Sub-pixel refinement**: an equiangular (V) or parabolic fit through the aggregated
   costs at ``d - 1, d, d + 1``.

``method="sgbm"`` runs OpenCV's semi-global matcher (Hirschmueller 2008) instead, with the
same filling, for comparison.

Everything here is numpy / OpenCV / numba (:mod:`ntuhr_vision.compiled`); no rclpy and no
message types.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from ntuhr_vision import compiled
from ntuhr_vision.errors import InvalidImageError, VisionConfigError
from ntuhr_vision.report_asw import match_report
from ntuhr_vision.wus import wus_candidates

# Labels of StereoResult.labels (uint8).
VALID = 0
OCCLUDED = 1  #: failed the left-right check
MISMATCHED = 2  #: failed the uniqueness, photometric, chromatic or ordering constraint
OUT_OF_VIEW = 3  #: the match would lie left of the right image's border

_BIG = np.float32(1e6)  # cost of a pruned / impossible candidate


@dataclass(frozen=True)
class MatcherConfig:
    """Parameters of :func:`compute_disparity`.

    Disparities searched are ``min_disparity .. min_disparity + num_disparities - 1`` [px].
    Colour values are on the 0..255 scale of 8-bit images.
    """

    num_disparities: int = 64  #: size of the search range [px]
    min_disparity: int = 0  #: first disparity searched [px]
    #: "asw": the adapted real-time matcher; "report": section 3 as written
    #: (:mod:`ntuhr_vision.report_asw`: window, gamma_c, gamma_p, report_tau, the limits,
    #: ordering, search); "sgbm": OpenCV
    method: Literal["asw", "report", "sgbm"] = "asw"
    aggregation: Literal["guided", "recursive", "exact"] = "recursive"
    # raw cost
    alpha: float = 0.9  #: weight of the gradient term, 0..1
    tau_color: float = 7.0  #: truncation of the mean YCC absolute difference [grey levels]
    tau_grad: float = 2.0  #: truncation of the luma-gradient difference [grey levels / px]
    chroma_weight: float = 1.0  #: weight of the chroma planes against luma in the colour term
    # guided aggregation
    radius: int = 9  #: guided-filter window radius [px] (window 2r+1)
    eps: float = 1e-4  #: guided-filter regulariser (intensities scaled to 0..1)
    # exact aggregation (Yoon & Kweon; the report: 32x32 window, gamma = 10)
    window: int = 33  #: support window side [px], odd
    gamma_c: float = 10.0  #: colour-similarity falloff [grey levels]
    gamma_p: float = 16.5  #: spatial-proximity falloff [px]
    # method="report" (ntuhr_vision.report_asw): the support is ``window`` / ``gamma_p`` at
    # 320 px width, scaled with the image; gamma_c as above; ordering / ordering_span shared
    report_tau: float = 40.0  #: truncation of the raw cost |dY| + |dCb| + |dCr| [grey levels]
    report_photometric: float = 20.0  #: max |dY| between matched pixels [grey levels]; 0 = off
    report_chromatic: float = 10.0  #: max chroma distance of matched pixels [grey levels]; 0 = off
    report_subpixel: bool = False  #: integer winners (True: the equiangular / parabolic fit)
    # recursive aggregation (colour links along scanlines)
    recursive_gamma_c: float = 20.0  #: colour falloff of one link [grey levels]
    recursive_gamma_p: float = 16.5  #: spatial falloff [px]
    # candidate search (ntuhr_vision.wus)
    #: "full": every disparity is a candidate; "wus": the winner-update search selects the
    #: ``candidates`` best disparities by block SAD (exactly), the aggregation decides among them
    search: Literal["full", "wus"] = "full"
    levels: int = 2  #: winner-update pyramid levels: SAD block side 2**levels [px]
    candidates: int = 4  #: disparities the winner-update search hands to the aggregation
    # constraints and post-processing
    uniqueness: float = 0.0  #: best must be below second-best * (1 - uniqueness); 0 = off
    photometric_threshold: float = 60.0  #: max |dY| between matched pixels; 0 = off
    chromatic_threshold: float = 40.0  #: max chroma distance of matched pixels; 0 = off
    ordering: bool = True  #: mark crossing matches on a scanline as mismatched
    ordering_span: int = 4  #: neighbours checked for crossing [px]
    speckle_size: int = 40  #: checked regions smaller than this [px] are mismatches; 0 = off
    speckle_range: float = 1.0  #: max disparity step inside one region [px]
    lr_check: bool = True
    lr_tolerance: float = 1.0  #: max |d_left - d_right| for a consistent match [px]
    #: right-view disparity: "mirror" runs the matcher on the mirrored pair (right-image
    #: weights), "shift" reads it off the left volume (cheaper; full search only)
    lr_mode: Literal["mirror", "shift"] = "shift"
    fill_occlusions: bool = True
    median_size: int = 5  #: median window (3 or 5) of the post-processing; 0 = off
    #: "all": median over the whole filled map (removes isolated mismatches too; structures
    #: thinner than about half the window go with them); "filled": over the filled pixels only
    median_scope: Literal["all", "filled"] = "all"
    #: colour-weighted median of the filled pixels before the median (guided-filter weights,
    #: radius [px], ``eps`` as the guided aggregation's); 0 = off. ``report_wm_radius`` is
    #: the report mode's (speed is no concern there), ``wm_radius`` the other methods'
    wm_radius: int = 0
    report_wm_radius: int = 9
    subpixel: bool = True
    subpixel_fit: Literal["parabola", "equiangular"] = "equiangular"
    # SGBM backend (OpenCV's stereo_match sample parameters)
    sgbm_block_size: int = 3
    sgbm_mode: Literal["hh", "sgbm", "3way"] = "hh"

    def __post_init__(self) -> None:
        def need(cond: bool, msg: str) -> None:
            if not cond:
                raise VisionConfigError(msg)

        need(int(self.num_disparities) == self.num_disparities and self.num_disparities >= 2,
             f"num_disparities {self.num_disparities} must be an integer >= 2")
        need(int(self.min_disparity) == self.min_disparity and self.min_disparity >= 0,
             f"min_disparity {self.min_disparity} must be an integer >= 0")
        need(self.method in ("asw", "report", "sgbm"),
             f"method {self.method!r} is not 'asw', 'report' or 'sgbm'")
        need(self.aggregation in ("guided", "recursive", "exact"),
             f"aggregation {self.aggregation!r} is not 'guided', 'recursive' or 'exact'")
        need(self.lr_mode in ("mirror", "shift"), f"lr_mode {self.lr_mode!r} is not 'mirror' or 'shift'")
        need(0.0 <= self.alpha <= 1.0, f"alpha {self.alpha} must lie in [0, 1]")
        for name in ("tau_color", "tau_grad", "gamma_c", "gamma_p", "eps", "recursive_gamma_c",
                     "recursive_gamma_p", "report_tau"):
            v = getattr(self, name)
            need(math.isfinite(v) and v > 0, f"{name} {v} must be a positive number")
        need(self.chroma_weight >= 0, f"chroma_weight {self.chroma_weight} must be >= 0")
        need(1 <= self.radius <= 64, f"radius {self.radius} must lie in 1..64 px")
        need(self.window % 2 == 1 and 3 <= self.window <= 101,
             f"window {self.window} must be odd, 3..101 px")
        need(self.search in ("full", "wus"), f"search {self.search!r} is not 'full' or 'wus'")
        need(1 <= self.levels <= 4, f"levels {self.levels} must lie in 1..4 (SAD block 2..16 px)")
        need(1 <= self.candidates <= 16, f"candidates {self.candidates} must lie in 1..16")
        need(0 <= self.uniqueness < 1, f"uniqueness {self.uniqueness} must lie in [0, 1)")
        need(min(self.photometric_threshold, self.chromatic_threshold, self.report_photometric,
                 self.report_chromatic) >= 0, "photometric/chromatic thresholds must be >= 0")
        need(1 <= self.ordering_span <= 32, f"ordering_span {self.ordering_span} must lie in 1..32")
        need(self.lr_tolerance >= 0, f"lr_tolerance {self.lr_tolerance} must be >= 0")
        need(0 <= self.speckle_size <= 100000, f"speckle_size {self.speckle_size} must lie in 0..100000 px")
        need(self.speckle_range > 0, f"speckle_range {self.speckle_range} must be > 0")
        need(self.subpixel_fit in ("parabola", "equiangular"),
             f"subpixel_fit {self.subpixel_fit!r} is not 'parabola' or 'equiangular'")
        need(self.median_size in (0, 3, 5), f"median_size {self.median_size} must be 0, 3 or 5")
        need(self.median_scope in ("all", "filled"), f"median_scope {self.median_scope!r} is not 'all' or 'filled'")
        need(0 <= self.wm_radius <= 64 and 0 <= self.report_wm_radius <= 64,
             f"wm_radius {self.wm_radius} / report_wm_radius {self.report_wm_radius} must lie in 0..64 px")
        need(self.sgbm_block_size % 2 == 1 and 1 <= self.sgbm_block_size <= 11,
             f"sgbm_block_size {self.sgbm_block_size} must be odd, 1..11")
        need(self.sgbm_mode in ("hh", "sgbm", "3way"),
             f"sgbm_mode {self.sgbm_mode!r} is not 'hh', 'sgbm' or '3way'")

    @property
    def max_disparity(self) -> int:
        """Largest disparity searched [px]."""
        return self.min_disparity + self.num_disparities - 1


@dataclass(frozen=True)
class StereoResult:
    """Output of :func:`compute_disparity`.

    disparity : (H, W) float32 [px], left view; NaN where there is no estimate (only when
        occlusion filling is off, or nothing valid lies on a scanline).
    raw : (H, W) float32 [px], the confident matches, unfiltered: NaN where labels != VALID
        (occluded, mismatched, out of view, or part of a small speckle region).
    labels : (H, W) uint8, VALID / OCCLUDED / MISMATCHED / OUT_OF_VIEW.
    timings_ms : stage name -> wall time [ms].
    stats : ``search_fraction``: full-resolution candidate costs the search evaluated /
        (pixels x disparities), 1 for the full search (ntuhr_vision.wus); the mean of both
        views with ``lr_mode="mirror"``. Empty for ``method="sgbm"``.
    """

    disparity: np.ndarray
    raw: np.ndarray
    labels: np.ndarray
    timings_ms: dict[str, float] = field(default_factory=dict)
    stats: dict[str, float] = field(default_factory=dict)

    @property
    def valid_fraction(self) -> float:
        return float(np.mean(self.labels == VALID))


# --------------------------------------------------------------------------- inputs


def check_pair(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate a rectified pair and return both as (H, W, 3) uint8 RGB.

    Grey (H, W) images are replicated to three channels.
    """
    out = []
    for name, img in (("left", left), ("right", right)):
        img = np.asarray(img)
        if img.dtype != np.uint8:
            raise InvalidImageError(f"{name} image has dtype {img.dtype}, expected uint8")
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        if img.ndim != 3 or img.shape[2] != 3:
            raise InvalidImageError(f"{name} image has shape {img.shape}, expected (H, W) or (H, W, 3)")
        if img.shape[0] < 8 or img.shape[1] < 8:
            raise InvalidImageError(f"{name} image {img.shape[1]}x{img.shape[0]} is smaller than 8x8")
        out.append(np.ascontiguousarray(img))
    if out[0].shape != out[1].shape:
        raise InvalidImageError(
            f"left image {out[0].shape[1]}x{out[0].shape[0]} and right image "
            f"{out[1].shape[1]}x{out[1].shape[0]} differ in size"
        )
    return out[0], out[1]


def rgb_to_ycc(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W, 3) float32 (Y, Cb, Cr), ITU-R BT.601, 0..255 scale."""
    ycrcb = cv2.cvtColor(rgb, cv2.COLOR_RGB2YCrCb).astype(np.float32)
    return ycrcb[:, :, [0, 2, 1]]


# --------------------------------------------------------------------------- raw cost


def _features(rgb: np.ndarray, chroma_weight: float, ycc: np.ndarray | None = None) -> np.ndarray:
    """(4, H, W) float32 planes: Y, w*Cb, w*Cr, d/dx Y (central difference), 0..255 scale
    (``ycc``: the image's :func:`rgb_to_ycc`, when already at hand)."""
    ycc = rgb_to_ycc(rgb) if ycc is None else ycc
    feat = np.empty((4,) + ycc.shape[:2], np.float32)
    feat[0] = ycc[:, :, 0]
    feat[1] = ycc[:, :, 1] * np.float32(chroma_weight)
    feat[2] = ycc[:, :, 2] * np.float32(chroma_weight)
    feat[3] = cv2.Sobel(feat[0], cv2.CV_32F, 1, 0, ksize=1, borderType=cv2.BORDER_REPLICATE) * 0.5
    return feat


def _pixel_cost(fl: np.ndarray, fr: np.ndarray, cfg: MatcherConfig) -> np.ndarray:
    """Truncated colour + gradient cost of feature planes (4, ...) -> (...) float32."""
    a = np.float32(cfg.alpha)
    color = np.abs(fl[0] - fr[0])
    color += np.abs(fl[1] - fr[1])
    color += np.abs(fl[2] - fr[2])
    color *= np.float32(1.0 / 3.0)
    np.minimum(color, np.float32(cfg.tau_color), out=color)
    color *= 1 - a
    grad = np.abs(fl[3] - fr[3])
    np.minimum(grad, np.float32(cfg.tau_grad), out=grad)
    grad *= a
    color += grad
    return color


def _border_cost(cfg: MatcherConfig) -> np.float32:
    return np.float32((1 - cfg.alpha) * cfg.tau_color + cfg.alpha * cfg.tau_grad)


def cost_volume(fl: np.ndarray, fr: np.ndarray, dmin: int, ndisp: int, cfg: MatcherConfig) -> np.ndarray:
    """Raw cost volume (H, W, ndisp) float32 for disparities dmin..dmin+ndisp-1.

    Pixels whose match falls outside the right image get the truncation cost.
    """
    h, w = fl.shape[1:]
    vol = np.full((h, w, ndisp), _border_cost(cfg), np.float32)
    # OpenCV arithmetic on interleaved (H, W, 3) colour: SIMD, no numpy temporaries
    cl, cr = np.ascontiguousarray(fl[:3].transpose(1, 2, 0)), np.ascontiguousarray(fr[:3].transpose(1, 2, 0))
    gl, gr = fl[3], fr[3]
    a = float(cfg.alpha)
    mix = np.full((1, 3), (1 - a) / 3.0, np.float32)
    tc, tg = float((1 - a) * cfg.tau_color), float(cfg.tau_grad)
    for k in range(ndisp):
        d = dmin + k
        if d >= w:
            break
        color = cv2.min(cv2.transform(cv2.absdiff(cl[:, d:], cr[:, : w - d]), mix), tc)
        grad = cv2.min(cv2.absdiff(gl[:, d:], gr[:, : w - d]), tg)
        vol[:, d:, k] = cv2.scaleAdd(grad, a, color)
    return vol


# --------------------------------------------------------------------------- aggregation


def _box(a: np.ndarray, r: int) -> np.ndarray:
    """Mean over a (2r+1)^2 window of each channel of (H, W[, C]) float32 (OpenCV; C chunked)."""
    k = (2 * r + 1, 2 * r + 1)
    if a.ndim == 2 or a.shape[2] <= 512:
        return cv2.boxFilter(a, -1, k, borderType=cv2.BORDER_REFLECT).reshape(a.shape)
    return np.concatenate(
        [cv2.boxFilter(np.ascontiguousarray(a[:, :, i : i + 512]), -1, k, borderType=cv2.BORDER_REFLECT)
         for i in range(0, a.shape[2], 512)], axis=2)


class GuidedFilter:
    """Colour-guided filter (He, Sun, Tang 2010) applied to many channels at once.

    guide : (H, W, 3) float32 colour image scaled to 0..1; radius [px]; eps regulariser.
    ``filter(p)`` smooths each channel of p (H, W, C) with the edge-aware kernel
    ``W_ij = 1/|w|^2 sum_k (1 + (I_i - mu_k)^T (Sigma_k + eps U)^-1 (I_j - mu_k))``: the
    colour-similarity support weight, evaluated with box filters only.
    """

    def __init__(self, guide: np.ndarray, radius: int, eps: float) -> None:
        self.r = int(radius)
        g = np.ascontiguousarray(guide, dtype=np.float32)
        self.guide = g
        mean = _box(g, self.r)
        self.mean = mean
        # covariance entries rr, rg, rb, gg, gb, bb (+ eps on the diagonal)
        prods = np.stack([g[..., 0] * g[..., 0], g[..., 0] * g[..., 1], g[..., 0] * g[..., 2],
                          g[..., 1] * g[..., 1], g[..., 1] * g[..., 2], g[..., 2] * g[..., 2]], axis=2)
        m = _box(prods, self.r)
        rr = m[..., 0] - mean[..., 0] ** 2 + eps
        rg = m[..., 1] - mean[..., 0] * mean[..., 1]
        rb = m[..., 2] - mean[..., 0] * mean[..., 2]
        gg = m[..., 3] - mean[..., 1] ** 2 + eps
        gb = m[..., 4] - mean[..., 1] * mean[..., 2]
        bb = m[..., 5] - mean[..., 2] ** 2 + eps
        # symmetric 3x3 inverse via the adjugate
        i_rr = gg * bb - gb * gb
        i_rg = gb * rb - rg * bb
        i_rb = rg * gb - gg * rb
        i_gg = rr * bb - rb * rb
        i_gb = rb * rg - rr * gb
        i_bb = rr * gg - rg * rg
        det = rr * i_rr + rg * i_rg + rb * i_rb
        inv = np.stack([i_rr, i_rg, i_rb, i_rg, i_gg, i_gb, i_rb, i_gb, i_bb], axis=2) / det[..., None]
        self.inv = inv.reshape(g.shape[:2] + (3, 3)).astype(np.float32)

    def filter(self, p: np.ndarray) -> np.ndarray:
        """p : (H, W, C) float32 -> (H, W, C) float32, each channel guided-filtered."""
        r, g, mu = self.r, self.guide, self.mean
        mean_p = _box(p, r)
        cov = [_box(g[..., c : c + 1] * p, r) - mu[..., c : c + 1] * mean_p for c in range(3)]
        inv = self.inv
        a = [inv[..., c, 0:1] * cov[0] + inv[..., c, 1:2] * cov[1] + inv[..., c, 2:3] * cov[2]
             for c in range(3)]
        b = mean_p - a[0] * mu[..., 0:1] - a[1] * mu[..., 1:2] - a[2] * mu[..., 2:3]
        q = _box(b, r)
        for c in range(3):
            q += _box(a[c], r) * g[..., c : c + 1]
        return q


def _recursive_pass(vol: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Two-sided first-order recursion along axis 0 of vol (N, M, C), in place.

    ``a[i]`` (N, M) is the weight linking sample i-1 and i. Returns
    ``out[i] = sum_j (prod of a between i and j) vol[j]`` (the centre counted once): the
    causal sweep goes into a copy, the anti-causal one runs in ``vol`` itself.
    """
    n = vol.shape[0]
    out = vol.copy()
    tmp = np.empty(vol.shape[1:], np.float32)
    for i in range(1, n):
        np.multiply(out[i - 1], a[i], out=tmp)
        out[i] += tmp
    for i in range(n - 2, -1, -1):
        np.multiply(vol[i + 1], a[i + 1], out=tmp)
        vol[i] += tmp  # vol[i] becomes the anti-causal sum S[i]
        out[i] += tmp
    return out


class RecursiveFilter:
    """Separable edge-aware recursive aggregation (Yang, "Recursive bilateral filtering", 2012).

    Along a scanline the support weight of q seen from p is the product of the links
    ``lambda * exp(-|c_i - c_{i-1}|_inf / gamma_c)`` between them, ``lambda = exp(-1/gamma_p)``:
    the colour-similarity times spatial-proximity weight of the ASW method, measured along
    the path (so it also stops at an edge that a far pixel's colour would hide). A horizontal
    then a vertical two-sided sweep, each normalised by the same sweep of a ones image, cost
    O(N D) with a Python loop over columns and rows only.
    """

    def __init__(self, ycc: np.ndarray, gamma_c: float, gamma_p: float) -> None:
        lam = math.exp(-1.0 / gamma_p)
        inv = np.float32(1.0 / gamma_c)
        h, w = ycc.shape[:2]
        ah = np.zeros((h, w), np.float32)
        ah[:, 1:] = np.abs(ycc[:, 1:] - ycc[:, :-1]).max(axis=2)
        av = np.zeros((h, w), np.float32)
        av[1:] = np.abs(ycc[1:] - ycc[:-1]).max(axis=2)
        self.ah_t = np.ascontiguousarray((lam * np.exp(-ah * inv)).T)[:, :, None]  # (W, H, 1)
        self.av = (lam * np.exp(-av * inv)).astype(np.float32)[:, :, None]  # (H, W, 1)
        self.norm_h = _recursive_pass(np.ones((w, h, 1), np.float32), self.ah_t)
        self.norm_v = _recursive_pass(np.ones((h, w, 1), np.float32), self.av)
        self.inv_norm_h = (1.0 / self.norm_h[:, :, 0]).astype(np.float32)  # (W, H)
        self.inv_norm_v = (1.0 / self.norm_v[:, :, 0]).astype(np.float32)  # (H, W)

    def filter(self, vol: np.ndarray) -> np.ndarray:
        """vol : (H, W, C) float32 (consumed) -> (H, W, C) float32 aggregated.

        The vertical sweep runs first on the (H, W, C) layout, the horizontal one on a
        (W, H, C) copy; the result is returned as a transposed view of that copy.
        """
        v = _recursive_pass(vol, self.av)
        v /= self.norm_v
        t = np.ascontiguousarray(v.transpose(1, 0, 2))
        del v
        t = _recursive_pass(t, self.ah_t)
        t /= self.norm_h
        return t.transpose(1, 0, 2)


def aggregate_exact(vol: np.ndarray, ycc_l: np.ndarray, ycc_r: np.ndarray, dmin: int,
                    cfg: MatcherConfig) -> np.ndarray:
    """Yoon-Kweon adaptive support-weight aggregation of a full cost volume.

    vol : (H, W, D) raw costs for disparities dmin..dmin+D-1; ycc_l, ycc_r : (H, W, 3).
    The weight of neighbour q of p is ``exp(-(|c_p - c_q|_2 / gamma_c + |p - q|_2 / gamma_p))``
    in the left image times the same in the right image at the matched positions.
    Loops over the window's offsets; vectorised over pixels and disparities.
    """
    h, w, nd = vol.shape
    half = cfg.window // 2
    pad_l = np.pad(ycc_l, ((half, half), (half, half), (0, 0)), mode="edge")
    pad_r = np.pad(ycc_r, ((half, half), (half, half), (0, 0)), mode="edge")
    pad_v = np.pad(vol, ((half, half), (half, half), (0, 0)), mode="edge")
    inv_gc = np.float32(1.0 / cfg.gamma_c)
    lead = dmin + nd - 1  # right columns x - d reach this far left of the image
    num = np.zeros((h, w, nd), np.float32)
    den = np.zeros((h, w, nd), np.float32)
    wgt = np.empty((h, w, nd), np.float32)
    for dy in range(-half, half + 1):
        for dx in range(-half, half + 1):
            sp = np.float32(math.exp(-2.0 * math.hypot(dy, dx) / cfg.gamma_p))
            ql = pad_l[half + dy : half + dy + h, half + dx : half + dx + w]
            wl = np.exp(-np.sqrt(((ql - ycc_l) ** 2).sum(axis=2)) * inv_gc) * sp
            # the right weight depends on the right pixel only: one (H, W) map per offset,
            # read at x - d for every disparity through a strided view (no per-d work)
            qr = pad_r[half + dy : half + dy + h, half + dx : half + dx + w]
            wr = np.exp(-np.sqrt(((qr - ycc_r) ** 2).sum(axis=2)) * inv_gc)
            wr = np.pad(wr, ((0, 0), (lead, 0)), mode="edge")
            wr_at = np.lib.stride_tricks.sliding_window_view(wr, nd, axis=1)[:, :w, ::-1]
            np.multiply(wr_at, wl[..., None], out=wgt)
            den += wgt
            wgt *= pad_v[half + dy : half + dy + h, half + dx : half + dx + w]
            num += wgt
    return num / den


# --------------------------------------------------------------------------- search


@dataclass
class _Level:
    """An aggregated cost volume (guided or exact aggregation): cost (H, W, D) float32 for
    disparities ``dmin .. dmin + D - 1`` (impossible ones = ``_BIG``)."""

    dmin: int
    cost: np.ndarray


def _guide01(rgb: np.ndarray) -> np.ndarray:
    return rgb.astype(np.float32) * np.float32(1.0 / 255.0)


def _search_volume(rgb_l: np.ndarray, rgb_r: np.ndarray, cfg: MatcherConfig) -> _Level:
    """The full aggregated volume with the guided filter or the exact window sum."""
    dmin, ndisp = cfg.min_disparity, cfg.num_disparities
    fl, fr = _features(rgb_l, cfg.chroma_weight), _features(rgb_r, cfg.chroma_weight)
    vol = cost_volume(fl, fr, dmin, ndisp, cfg)
    if cfg.aggregation == "exact":
        agg = aggregate_exact(vol, rgb_to_ycc(rgb_l), rgb_to_ycc(rgb_r), dmin, cfg)
    else:
        agg = GuidedFilter(_guide01(rgb_l), cfg.radius, cfg.eps).filter(vol)
    w = agg.shape[1]
    # a disparity whose match leaves the right image is impossible, not merely expensive:
    # column x admits d <= x only (written column by column in a column-major volume)
    cols = agg.transpose(1, 0, 2)
    for x in range(min(w, dmin + ndisp - 1)):
        cols[x, :, max(0, x - dmin + 1):] = _BIG
    return _Level(dmin=dmin, cost=agg)


def _subpixel_delta(c0: np.ndarray, cm: np.ndarray, cp: np.ndarray, ok: np.ndarray,
                    cfg: MatcherConfig) -> np.ndarray:
    if cfg.subpixel_fit == "equiangular":
        # a V through the three costs: matches the L1-like shape of truncated AD costs and
        # has less pull toward integers ("pixel locking") than the parabola
        denom = 2 * (np.maximum(cm, cp) - c0)
    else:
        denom = 2 * (cm - 2 * c0 + cp)
    ok = ok & (denom > 1e-9)
    delta = np.where(ok, (cm - cp) / np.where(ok, denom, 1), 0).astype(np.float32)
    return np.clip(delta, -0.5, 0.5)


def _wta(level: _Level, cfg: MatcherConfig,
         cand: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Winner-takes-all with sub-pixel refinement and the uniqueness test, on a volume.

    ``cand`` (H, W, K) int32 disparities (-1 = none): the winner is taken among them only
    (the sub-pixel fit and the uniqueness test still see every disparity).
    Returns disparity (H, W) float32, winner cost (H, W) and a bool mask of uniqueness failures.
    """
    vol = level.cost
    nd = vol.shape[2]
    if cand is None:
        j = np.argmin(vol, axis=2)[..., None]
    else:
        k = cand - level.dmin
        ok = (k >= 0) & (k < nd)
        ck = np.where(ok, np.take_along_axis(vol, np.clip(k, 0, nd - 1), axis=2), _BIG)
        j = np.take_along_axis(np.clip(k, 0, nd - 1), np.argmin(ck, axis=2)[..., None], axis=2)
    c0 = np.take_along_axis(vol, j, axis=2)[..., 0]
    j = j[..., 0]
    disp = (level.dmin + j).astype(np.float32)
    not_unique = np.zeros(j.shape, bool)
    if cfg.uniqueness > 0:
        far = np.abs(np.arange(nd)[None, None, :] - j[..., None]) > 1
        second = np.where(far, vol, _BIG).min(axis=2)
        not_unique = (second < _BIG) & (c0 >= second * np.float32(1 - cfg.uniqueness))
    if cfg.subpixel:
        jm, jp = np.maximum(j - 1, 0), np.minimum(j + 1, nd - 1)
        cm = np.take_along_axis(vol, jm[..., None], axis=2)[..., 0]
        cp = np.take_along_axis(vol, jp[..., None], axis=2)[..., 0]
        ok = (j > 0) & (j < nd - 1) & (cm < _BIG) & (cp < _BIG)
        disp = disp + _subpixel_delta(c0, cm, cp, ok, cfg)
    return disp, c0, not_unique


def _recursive_links(ycc: np.ndarray, cfg: MatcherConfig) -> tuple[np.ndarray, ...]:
    return compiled.recursive_links(ycc, np.float32(math.exp(-1.0 / cfg.recursive_gamma_p)),
                                    np.float32(1.0 / cfg.recursive_gamma_c))


def _candidates(rgb_l: np.ndarray, rgb_r: np.ndarray, cfg: MatcherConfig) -> tuple[np.ndarray | None, float]:
    """The winner-update search's candidates (H, W, K) and its search fraction (None, 1.0
    for the full search)."""
    if cfg.search == "full":
        return None, 1.0
    res = wus_candidates(rgb_l, rgb_r, cfg.min_disparity, cfg.num_disparities, cfg.levels, cfg.candidates)
    return res.disparities, res.search_fraction


def _match_one_view(rgb_l: np.ndarray, rgb_r: np.ndarray, ycc_l: np.ndarray, ycc_r: np.ndarray,
                    cfg: MatcherConfig, want_right: bool
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None, float]:
    """Search, aggregation and winners of the left view of a pair (ycc: their rgb_to_ycc).

    Returns disparity, winner cost, uniqueness failures (H, W), the right view's winners
    read off the left volume (when ``want_right`` and the volume is a full one, else None)
    and the search fraction.
    """
    compiled.ensure_compiled()
    cand, fraction = _candidates(rgb_l, rgb_r, cfg)
    if cfg.aggregation == "recursive":
        fl, fr = _features(rgb_l, cfg.chroma_weight, ycc_l), _features(rgb_r, cfg.chroma_weight, ycc_r)
        av, ah, inv_nv, inv_nh = _recursive_links(ycc_l, cfg)
        a = np.float32(cfg.alpha)
        h, w = rgb_l.shape[:2]
        disp, cost, not_unique, disp_r = compiled.aggregate_wta(
            fl, fr, int(cfg.min_disparity), int(cfg.num_disparities), a,
            np.float32((1 - cfg.alpha) * cfg.tau_color), np.float32(cfg.tau_grad), _border_cost(cfg),
            av, inv_nv, ah, inv_nh, cand if cand is not None else np.zeros((h, w, 0), np.int32),
            np.float32(cfg.uniqueness), bool(cfg.subpixel), cfg.subpixel_fit == "equiangular",
            bool(want_right))
        return disp, cost, not_unique, (disp_r if want_right else None), fraction
    if cfg.aggregation == "exact" and cand is not None:
        # the report's order: the winner-update search selects, the exact support-weight
        # window sum decides, evaluated at the candidates (and the winner's neighbours) only
        compiled.ensure_compiled("exact")
        half = cfg.window // 2
        off = np.arange(-half, half + 1)
        sp = np.exp(-2.0 * np.hypot(off[:, None], off[None, :]) / cfg.gamma_p).astype(np.float32)
        fl, fr = _features(rgb_l, cfg.chroma_weight, ycc_l), _features(rgb_r, cfg.chroma_weight, ycc_r)
        disp, cost, not_unique = compiled.asw_at_candidates(
            ycc_l, ycc_r, fl, fr, cand, int(cfg.min_disparity), int(cfg.num_disparities), half,
            np.float32(1.0 / cfg.gamma_c), sp, np.float32(cfg.alpha),
            np.float32((1 - cfg.alpha) * cfg.tau_color), np.float32(cfg.tau_grad), _border_cost(cfg),
            np.float32(cfg.uniqueness), bool(cfg.subpixel), cfg.subpixel_fit == "equiangular")
        return disp, cost, not_unique, None, fraction
    level = _search_volume(rgb_l, rgb_r, cfg)
    disp, cost, not_unique = _wta(level, cfg, cand)
    return disp, cost, not_unique, (_right_from_left(level) if want_right else None), fraction


# --------------------------------------------------------------------------- constraints


def _photo_chroma_fail(ycc_l: np.ndarray, ycc_r: np.ndarray, disp: np.ndarray,
                       photometric: float, chromatic: float) -> np.ndarray:
    """Matched pixels whose luma (photometric) or chroma (chromatic) differ by more than the
    limits [grey levels] (0 = that limit off).

    ycc_l, ycc_r : (H, W, 3) float32 Y, Cb, Cr of the pair."""
    if photometric <= 0 and chromatic <= 0:
        return np.zeros(disp.shape, bool)
    # compare small neighbourhood means: single pixels alias at edges
    return compiled.photo_chroma_fail(cv2.blur(ycc_l, (3, 3)), cv2.blur(ycc_r, (3, 3)), disp,
                                      float(photometric), float(chromatic))


def ordering_violations(disp: np.ndarray, cost: np.ndarray, span: int) -> np.ndarray:
    """Pixels of crossing match pairs on a scanline (the ordering constraint).

    Left pixels x1 < x2 (within ``span``) cross when x1 - d1 > x2 - d2 + 1; of each crossing
    pair the one with the larger aggregated cost is flagged. disp, cost : (H, W).
    """
    return compiled.ordering_check(np.ascontiguousarray(disp, np.float32),
                                   np.ascontiguousarray(cost, np.float32), int(span))


def lr_consistency(disp_l: np.ndarray, disp_r: np.ndarray, tolerance: float) -> np.ndarray:
    """Bool (H, W): left pixels whose right-view disparity disagrees (occluded)."""
    return compiled.lr_check(np.ascontiguousarray(disp_l, np.float32),
                             np.ascontiguousarray(disp_r, np.float32), float(tolerance))


def left_band_out_of_view(disp: np.ndarray, valid: np.ndarray, max_disparity: int) -> np.ndarray:
    """Pixels of the left band whose surface would be matched outside the right image.

    Left of column ``max_disparity`` the search is cut short (d <= x), so the winner there
    may be a wrong small disparity that even passes the left-right check. Assuming each
    pixel continues the surface of the first valid pixel of its row at or right of the
    band, a pixel at column x < that disparity has its match outside the view. Returns a
    bool (H, W) mask.
    """
    h, w = disp.shape
    band = min(int(max_disparity), w)
    if band <= 0 or band >= w:
        return np.zeros((h, w), bool)
    right = valid[:, band:]
    has = right.any(axis=1)
    first = np.argmax(right, axis=1) + band
    ref = np.where(has, disp[np.arange(h), first], np.inf)
    mask = np.zeros((h, w), bool)
    mask[:, :band] = np.arange(band)[None, :] < ref[:, None]
    return mask


def speckles(disp: np.ndarray, valid: np.ndarray, max_size: int, max_diff: float) -> np.ndarray:
    """Valid pixels in connected regions (steps <= max_diff px) of fewer than max_size pixels.

    Small islands of consistent-looking disparity are typical of wrong matches (the
    speckle filter of OpenCV's SGBM, ``cv2.filterSpeckles``, on 1/16 px fixed point).
    """
    if max_size <= 0:
        return np.zeros(disp.shape, bool)
    fixed = np.where(valid, np.clip(np.rint(disp * 16), 0, 32000), -16).astype(np.int16)
    before = fixed.copy()
    cv2.filterSpeckles(fixed, -16, int(max_size), int(round(max_diff * 16)))
    return valid & (fixed != before)


def fill_invalid(disp: np.ndarray, invalid: np.ndarray) -> np.ndarray:
    """Fill each invalid run with the smaller (background) of its valid neighbours on the row.

    Runs touching the border take the one neighbour they have; rows with no valid pixel stay
    NaN (compiled: one pass per row).
    """
    return compiled.fill_scanlines(np.ascontiguousarray(disp, np.float32),
                                   np.ascontiguousarray(invalid, bool))


def weighted_median(disp: np.ndarray, rgb: np.ndarray, dmin: int, ndisp: int, radius: int,
                    eps: float, chunk: int = 8) -> np.ndarray:
    """(H, W) float32: the colour-weighted median of ``disp`` around each pixel.

    Each pixel's estimate, rounded to a disparity level of ``dmin .. dmin + ndisp - 1``,
    votes for its level with the colour-guided filter's weight (``GuidedFilter(rgb,
    radius, eps)``: the support weight of a pixel in the window of a centre of similar
    colour); the result is the level where the cumulative vote reaches half of the total
    (Ma et al. 2013, "constant time weighted median filtering"). NaN pixels do not vote;
    where nothing votes the result is NaN. The levels are filtered ``chunk`` at a time.
    """
    gf = GuidedFilter(_guide01(rgb), radius, eps)
    finite = np.isfinite(disp)
    level = np.full(disp.shape, -1, np.int32)
    level[finite] = np.clip(np.rint(disp[finite]), dmin, dmin + ndisp - 1).astype(np.int32) - dmin
    half = 0.5 * gf.filter(finite.astype(np.float32)[..., None])[..., 0]
    cum = np.zeros(disp.shape, np.float32)
    out = np.full(disp.shape, np.nan, np.float32)
    todo = half > 1e-6
    for k0 in range(0, ndisp, chunk):
        ks = np.arange(k0, min(k0 + chunk, ndisp))
        votes = gf.filter((level[..., None] == ks).astype(np.float32))
        for j, k in enumerate(ks):
            cum += votes[..., j]
            hit = todo & (cum >= half)
            out[hit] = dmin + k
            todo &= ~hit
    return out


def postprocess(dense: np.ndarray, rgb: np.ndarray, cfg: MatcherConfig) -> np.ndarray:
    """The dense map from the checked matches ``dense`` (NaN = none) of the left view ``rgb``:
    scanline filling, the weighted median of the filled pixels (``report_wm_radius`` in the
    report mode, else ``wm_radius``; 0 = none), then the ``median_size`` median."""
    invalid = ~np.isfinite(dense)
    out = dense
    if cfg.fill_occlusions and invalid.any():
        out = fill_invalid(dense, invalid)
        wm_r = cfg.report_wm_radius if cfg.method == "report" else cfg.wm_radius
        if wm_r:
            # the checked matches vote, the filled values (guesses) do not
            wm = weighted_median(dense, rgb, cfg.min_disparity, cfg.num_disparities, wm_r, cfg.eps)
            out = np.where(invalid & np.isfinite(wm), wm, out)
        if cfg.median_size:
            # the line fill leaves streaks; the median removes them and isolated mismatches
            finite = np.isfinite(out)
            med = cv2.medianBlur(np.where(finite, out, 0).astype(np.float32), cfg.median_size)
            where = finite if cfg.median_scope == "all" else invalid & finite
            out = np.where(where, med, out)
    return out


# --------------------------------------------------------------------------- front ends


def _right_from_left(level: _Level) -> np.ndarray:
    """Right-view WTA disparity read off a full left cost volume: C_R(x, d) = C_L(x + d, d)."""
    h, w, nd = level.cost.shape
    dmin = level.dmin
    # column-major (W, H, D): free when the aggregator left the volume in that layout
    cols = np.ascontiguousarray(level.cost.transpose(1, 0, 2))
    # right pixel xr gets C_L(xr + d, d) from left column x = xr + d: column x feeds the
    # reversed window xr = x - dmin - k of the running minimum, one (H, D) slab at a time
    pad = nd + dmin
    best = np.full((w + pad, h), _BIG, np.float32)
    arg = np.zeros((w + pad, h), np.float32)
    dvals = (dmin + np.arange(nd, dtype=np.float32))[::-1]
    better = np.empty((nd, h), bool)
    for x in range(w):
        lo = x - dmin - nd + 1 + pad  # window rows for k = nd-1 .. 0, shifted by pad
        win_b = best[lo : lo + nd]
        slab = cols[x].T[::-1]  # (D, H), row i <-> k = nd-1-i
        np.less(slab, win_b, out=better)
        np.copyto(win_b, slab, where=better)
        np.copyto(arg[lo : lo + nd], dvals[:, None], where=better)
    return np.ascontiguousarray(arg[pad:].T)


def _sgbm(rgb_l: np.ndarray, rgb_r: np.ndarray, cfg: MatcherConfig) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV SGBM with the parameters of OpenCV's stereo_match sample; NaN = no estimate.

    SGBM searches a multiple of 16 disparities and leaves the band left of its largest one
    empty. So that it covers the same pixels as our matcher (whose band ends at
    ``max_disparity``), the pair is extended on the left by the surplus (edge replication)
    and cropped back; estimates beyond ``max_disparity`` count as none.
    """
    nd = int(math.ceil(cfg.num_disparities / 16.0) * 16)
    surplus = nd - cfg.num_disparities
    bs = cfg.sgbm_block_size
    mode = {"hh": cv2.STEREO_SGBM_MODE_HH, "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
            "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY}[cfg.sgbm_mode]
    sgbm = cv2.StereoSGBM_create(
        minDisparity=cfg.min_disparity, numDisparities=nd, blockSize=bs,
        P1=8 * 3 * bs * bs, P2=32 * 3 * bs * bs, disp12MaxDiff=1, preFilterCap=63,
        uniquenessRatio=10, speckleWindowSize=100, speckleRange=32, mode=mode)
    bgr = [cv2.copyMakeBorder(cv2.cvtColor(im, cv2.COLOR_RGB2BGR), 0, 0, surplus, 0, cv2.BORDER_REPLICATE)
           for im in (rgb_l, rgb_r)]
    raw = sgbm.compute(bgr[0], bgr[1])[:, surplus:].astype(np.float32) / 16.0
    invalid = (raw < cfg.min_disparity) | (raw > cfg.max_disparity)
    return np.where(invalid, np.nan, raw).astype(np.float32), invalid


def compute_disparity(left: np.ndarray, right: np.ndarray,
                      config: MatcherConfig | None = None) -> StereoResult:
    """Disparity of a rectified pair, left view.

    Parameters
    ----------
    left, right : (H, W, 3) uint8 RGB (or (H, W) uint8 grey) rectified images, same size.
    config : MatcherConfig, defaults to ``MatcherConfig()``.

    Returns
    -------
    StereoResult with disparity (H, W) float32 [px] in ``min_disparity .. max_disparity``.
    """
    cfg = config or MatcherConfig()
    rgb_l, rgb_r = check_pair(left, right)
    timings: dict[str, float] = {}
    stats: dict[str, float] = {}
    t0 = time.perf_counter()
    h, w = rgb_l.shape[:2]
    labels = np.zeros((h, w), np.uint8)
    if cfg.method == "sgbm":
        raw, invalid = _sgbm(rgb_l, rgb_r, cfg)
        labels[invalid] = OCCLUDED
        dense = raw
        timings["match"] = (time.perf_counter() - t0) * 1e3
    elif cfg.method == "report":
        ycc_l, ycc_r = rgb_to_ycc(rgb_l), rgb_to_ycc(rgb_r)
        disp, _, failed, fraction = match_report(rgb_l, rgb_r, ycc_l, ycc_r, cfg)
        stats["search_fraction"] = fraction
        timings["match_left"] = (time.perf_counter() - t0) * 1e3
        known = np.isfinite(disp)
        failed |= _photo_chroma_fail(ycc_l, ycc_r, np.where(known, disp, 0).astype(np.float32),
                                     cfg.report_photometric, cfg.report_chromatic)
        labels[failed] = MISMATCHED
        labels[~known | left_band_out_of_view(disp, labels == VALID, cfg.max_disparity)] = OUT_OF_VIEW
        dense = raw = np.where(labels == VALID, disp, np.nan).astype(np.float32)
    else:
        shift = cfg.lr_check and cfg.lr_mode == "shift"
        ycc_l, ycc_r = rgb_to_ycc(rgb_l), rgb_to_ycc(rgb_r)
        disp, cost, not_unique, disp_r, fraction = _match_one_view(rgb_l, rgb_r, ycc_l, ycc_r, cfg, shift)
        stats["search_fraction"] = fraction
        timings["match_left"] = (time.perf_counter() - t0) * 1e3
        xs = np.arange(w)[None, :]
        out_of_view = xs - np.rint(disp) < 0
        mismatched = not_unique | _photo_chroma_fail(ycc_l, ycc_r, disp, cfg.photometric_threshold,
                                                     cfg.chromatic_threshold)
        if cfg.ordering:
            mismatched |= ordering_violations(disp, cost, cfg.ordering_span)
        occluded = np.zeros((h, w), bool)
        if cfg.lr_check:
            t1 = time.perf_counter()
            if disp_r is None:
                # the right-reference disparity: the same pipeline on the mirrored pair
                mirrored = _match_one_view(np.ascontiguousarray(rgb_r[:, ::-1]),
                                           np.ascontiguousarray(rgb_l[:, ::-1]),
                                           np.ascontiguousarray(ycc_r[:, ::-1]),
                                           np.ascontiguousarray(ycc_l[:, ::-1]), cfg, False)
                disp_r = mirrored[0][:, ::-1]
                stats["search_fraction"] = (fraction + mirrored[4]) / 2
            occluded = lr_consistency(disp, disp_r, cfg.lr_tolerance)
            timings["match_right"] = (time.perf_counter() - t1) * 1e3
        labels[mismatched] = MISMATCHED
        labels[occluded] = OCCLUDED
        out_of_view |= left_band_out_of_view(disp, labels == VALID, cfg.max_disparity)
        labels[out_of_view] = OUT_OF_VIEW
        # speckles stay in the dense map (they are often thin foreground, which the
        # background fill would erase) but leave the confident subset that feeds /depth
        dense = np.where(labels == VALID, disp, np.nan).astype(np.float32)
        labels[speckles(disp, labels == VALID, cfg.speckle_size, cfg.speckle_range)] = MISMATCHED
        raw = np.where(labels == VALID, disp, np.nan).astype(np.float32)
    t2 = time.perf_counter()
    out = postprocess(dense, rgb_l, cfg)
    timings["postprocess"] = (time.perf_counter() - t2) * 1e3
    timings["total"] = (time.perf_counter() - t0) * 1e3
    return StereoResult(disparity=out.astype(np.float32), raw=raw, labels=labels, timings_ms=timings,
                        stats=stats)
