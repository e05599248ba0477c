"""A member's own adaptive appearance: target-vs-surround colour back-projection + grey template.

The shared skin probability of Multi-CAMSHIFT (report 4.2) answers "is this skin?", which a
dim room, a yellow shirt or a 20 px face on a beach answer badly. A member that carries an
:class:`AppearanceModel` is instead moved on a probability image of its *own*:

1. **Discriminative colour back-projection.** RGB quantised to ``bits`` per channel; the
   histogram of the target box ``H_o`` and of its surround (the box grown ``surround``
   times, minus the box) ``H_s`` give per colour ``P(target | c) = H_o / (H_o + H_s)``
   (raw counts, so the larger surround is the prior; unseen colours 0.5). The map is made
   only in a region ``roi`` times the box around the prediction and CAMSHIFT's mean-shift
   step (``cv2.meanShift``) moves the window on it: colours of the face that the
   surroundings lack pull, colours it shares with them (a skin-coloured shirt, the dark
   room) do not.
2. **Scale and position from a grey template.** Colour mass says little about size (a
   face's map shrinks to its brightest skin). A grey template of the target, resampled to
   ``template_px`` wide, is matched (normalised cross-correlation) around the mean-shift
   answer at the scales ``scales`` with a margin of ``search_margin`` box sizes; the best
   match sets the new centre and size.
   **Size check from the colour region.** The template's scale search drifts (a slightly
   smaller box matches a little better, frame after frame). The target's region of the
   back-projection (pixels above the midpoint of the box core's and the surrounding ring's
   mean probability, the connected part under the centre) has a size whose ratio to the box
   is learnt on the first frame; each frame the box is pulled ``seg_rate`` of the way
   towards the size that ratio implies (at most 3 %).
3. **Adaptation from confident frames.** When the match scores at least ``update_ncc`` the
   template is blended with the new patch (rate ``template_rate``); when the box's mean
   probability is at least ``update_density`` the two histograms are blended with the new
   ones (rate ``colour_rate``). Below ``min_ncc`` the match is not trusted: the member keeps
   the mean-shift centre and its size.
4. **Size re-estimated by a face detector** (optional: a ``detector`` given, e.g. the face
   model's face/non-face stage; it is called, never trained here). The template, the colour
   region and the updates all let the size drift, none of them independent of the box. Every
   ``rescale_every`` frames the detector scores crops at ``rescale_scales`` times the box
   (around the centre); on the first frame the best-scoring scale is learnt (the detector's
   own framing of a face relative to this sequence's box). When the best crop's score exceeds
   the detector's threshold + ``rescale_margin`` and its scale (relative to the learnt one)
   is not 1, the box is moved ``rescale_rate`` of the way to it; otherwise nothing changes
   (the back of a head, a face the detector does not believe).
5. **Size anchored to the first frame** (optional: ``anchor_rate`` > 0). The adapted template
   follows the target's changes and its own errors alike (a box that shrank onto part of the
   head keeps matching the part: the template update problem, Matthews, Ishikawa, Baker,
   PAMI 2004, whose cure is to correct the updated answer against the first template). The
   first frame's template, never updated, is matched around the answer at ``anchor_scales``
   times the box (``anchor_margin`` box sizes around it); when it matches with NCC of at
   least ``anchor_ncc`` (the target looks as it did at the start) the box is moved
   ``anchor_rate`` of the way to its best scale; otherwise (a turned head, another light)
   nothing changes.

Grey video (all channels equal) needs no special case: the quantised "colour" is then the
intensity and the template is grey anyway (:attr:`AppearanceModel.grey` says so).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from ntuhr_faces.errors import BadImage
from ntuhr_faces.skin import check_colour_image


@dataclass(frozen=True)
class AppearanceConfig:
    """Parameters of :class:`AppearanceModel` (sizes relative to the target box).

    bits : colour quantisation per channel (RGB, 2**(3 bits) bins).
    surround : the surround histogram covers the box grown this many times.
    roi : the back-projection is computed over the box grown this many times (+ 8 px).
    template_px : width the grey template is resampled to [px].
    search_margin : the template is searched this many box sizes around the mean-shift answer.
    scales : box scale changes tried per frame.
    seg_rate : share of the way the box size is pulled towards the colour region's size.
    min_ncc : a template match below this is not trusted (keep the colour answer).
    update_ncc, template_rate : template blended with rate ``template_rate`` when matched >= update_ncc.
    update_density, colour_rate : histograms blended when the box's mean probability >= update_density.
    max_iterations, epsilon_px : mean-shift termination.
    rescale_every : frames between the detector's size checks (0: never; only with a detector).
    rescale_scales : box scales the detector scores around the current box.
    rescale_margin : a size check is accepted when the best score > detector threshold + this.
    rescale_rate : share of the way the box is moved to the detector's best scale.
    anchor_rate : share of the way the box is moved to the first template's best scale (0: never).
    anchor_ncc : the first template's match must reach this NCC for its scale to count.
    anchor_scales : box scales the first template is matched at.
    anchor_margin : the first template is searched this many box sizes around the answer.
    """

    # template_px, seg_rate, template_rate / colour_rate and bits: the point chosen on the first
    # half of every shared sequence's frames (benchmarks/faces_tune.py --protocol halves; the
    # second halves are its held-out figures, docs/faces.md "Tracking real video")
    bits: int = 3
    surround: float = 3.0
    roi: float = 3.0
    template_px: int = 24
    search_margin: float = 0.2
    scales: tuple[float, ...] = (0.96, 0.98, 1.0, 1.02, 1.04)
    seg_rate: float = 0.02
    min_ncc: float = 0.3
    update_ncc: float = 0.5
    template_rate: float = 0.1
    update_density: float = 0.4
    colour_rate: float = 0.1
    max_iterations: int = 10
    epsilon_px: float = 1.0
    # rescale_*: chosen on the first halves with the point above fixed (faces_tune.py --protocol halves)
    rescale_every: int = 5
    rescale_scales: tuple[float, ...] = (0.8, 0.9, 1.0, 1.1, 1.25)
    rescale_margin: float = 0.25
    rescale_rate: float = 0.25
    anchor_rate: float = 0.0
    anchor_ncc: float = 0.8
    anchor_scales: tuple[float, ...] = (0.85, 0.92, 1.0, 1.08, 1.17)
    anchor_margin: float = 0.1

    def __post_init__(self) -> None:
        if not (2 <= self.bits <= 6):
            raise ValueError(f"bits {self.bits} must lie in 2..6")
        if not (self.surround > 1.0 and self.roi >= 1.0):
            raise ValueError(f"surround {self.surround} must be > 1 and roi {self.roi} >= 1")
        if not (8 <= self.template_px <= 128):
            raise ValueError(f"template_px {self.template_px} must lie in 8..128")
        if not (0.0 <= self.search_margin <= 1.0):
            raise ValueError(f"search_margin {self.search_margin} must lie in [0, 1]")
        if not self.scales or min(self.scales) <= 0:
            raise ValueError(f"scales {self.scales} must be non-empty and positive")
        for name in ("min_ncc", "update_ncc"):
            if not (-1.0 <= getattr(self, name) <= 1.0):
                raise ValueError(f"{name} {getattr(self, name)} must lie in [-1, 1]")
        for name in ("template_rate", "colour_rate", "update_density", "seg_rate"):
            if not (0.0 <= getattr(self, name) <= 1.0):
                raise ValueError(f"{name} {getattr(self, name)} must lie in [0, 1]")
        if self.max_iterations < 1 or not (self.epsilon_px > 0):
            raise ValueError("max_iterations must be >= 1 and epsilon_px > 0")
        if self.rescale_every < 0 or not (0.0 <= self.rescale_rate <= 1.0):
            raise ValueError(f"rescale_every {self.rescale_every} must be >= 0 and rescale_rate "
                             f"{self.rescale_rate} lie in [0, 1]")
        if 1.0 not in self.rescale_scales or min(self.rescale_scales) <= 0:
            raise ValueError(f"rescale_scales {self.rescale_scales} must be positive and hold 1.0")
        if not (0.0 <= self.anchor_rate <= 1.0) or not (-1.0 <= self.anchor_ncc <= 1.0):
            raise ValueError(f"anchor_rate {self.anchor_rate} must lie in [0, 1] and anchor_ncc "
                             f"{self.anchor_ncc} in [-1, 1]")
        if 1.0 not in self.anchor_scales or min(self.anchor_scales) <= 0:
            raise ValueError(f"anchor_scales {self.anchor_scales} must be positive and hold 1.0")
        if not (0.0 <= self.anchor_margin <= 1.0):
            raise ValueError(f"anchor_margin {self.anchor_margin} must lie in [0, 1]")


def _clip(x0: float, y0: float, x1: float, y1: float, W: int, H: int) -> tuple[int, int, int, int]:
    return max(0, int(x0)), max(0, int(y0)), min(W, int(x1)), min(H, int(y1))


class FaceScorer(Protocol):
    """What step 4 needs of a face detector (``ntuhr_faces.classifiers.FaceDetector`` is one)."""

    threshold: float

    def score(self, crops: Sequence[np.ndarray]) -> np.ndarray: ...


CROP_PX = 48  # the detector's crops are resampled to this square (it resizes to its own size)


class AppearanceModel:
    """One target's adaptive colour histograms and grey template (see the module docstring)."""

    def __init__(self, frame_bgr: np.ndarray, box: tuple[float, float, float, float],
                 config: AppearanceConfig | None = None, detector: FaceScorer | None = None):
        self.config = config or AppearanceConfig()
        img = check_colour_image(frame_bgr, "appearance frame")
        x, y, w, h = (float(v) for v in box)
        H, W = img.shape[:2]
        if not (w >= 2 and h >= 2) or not np.all(np.isfinite([x, y, w, h])):
            raise BadImage(f"appearance box {box} must be finite and at least 2x2 px")
        if x + w <= 0 or y + h <= 0 or x >= W or y >= H:
            raise BadImage(f"appearance box {box} lies outside the {W}x{H} frame")
        self.aspect = h / w
        cx, cy = x + w / 2, y + h / 2
        self.h_target, self.h_surround = self._histograms(img, cx, cy, w, h)
        self.template = self._patch(self._grey(img), cx, cy, w)
        self.anchor = self.template.copy()  # the first frame's template, never updated (step 5)
        self.last_anchor_ncc = 1.0
        self._seg_ratio: float | None = None  # colour region size / box width, first frame
        self.grey = bool(np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 1], img[..., 2]))
        self.last_ncc = 1.0
        self.last_density = 1.0
        c = self.config
        self._criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, c.max_iterations, c.epsilon_px)
        self.detector = detector if c.rescale_every > 0 else None
        self._frames = 0
        self._face_scale = 1.0  # the detector's best scale of the first box (step 4)
        if self.detector is not None:
            scores = self._face_scores(img, cx, cy, w, 1.0)
            if scores.max() > self.detector.threshold:
                self._face_scale = float(c.rescale_scales[int(np.argmax(scores))])

    # -- pieces -------------------------------------------------------------------------
    def _index(self, img: np.ndarray) -> np.ndarray:
        b = self.config.bits
        q = (img >> (8 - b)).astype(np.int32)
        return (q[..., 0] << (2 * b)) | (q[..., 1] << b) | q[..., 2]

    def _histograms(self, img: np.ndarray, cx: float, cy: float, w: float, h: float):
        H, W = img.shape[:2]
        n = 1 << (3 * self.config.bits)
        k = self.config.surround
        ox0, oy0, ox1, oy1 = _clip(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, W, H)
        sx0, sy0, sx1, sy1 = _clip(cx - k * w / 2, cy - k * h / 2, cx + k * w / 2, cy + k * h / 2, W, H)
        target = np.bincount(self._index(img[oy0:oy1, ox0:ox1]).ravel(), minlength=n).astype(np.float64)
        whole = np.bincount(self._index(img[sy0:sy1, sx0:sx1]).ravel(), minlength=n).astype(np.float64)
        return target, whole - target

    def lut(self) -> np.ndarray:
        """(2**(3 bits),) float32 table of P(target | colour)."""
        t, s = self.h_target, self.h_surround
        tot = t + s
        return np.where(tot > 0, t / np.maximum(tot, 1e-12), 0.5).astype(np.float32)

    @staticmethod
    def _grey(img: np.ndarray) -> np.ndarray:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)

    def _patch(self, grey: np.ndarray, cx: float, cy: float, w: float, margin: float = 0.0) -> np.ndarray:
        """The box of width ``w`` (aspect kept) centred on (cx, cy), grown by ``margin`` box
        sizes on each side, resampled so the box is ``template_px`` wide."""
        t = self.config.template_px
        f = t / w
        h = w * self.aspect
        x0, y0 = cx - w / 2 - margin * w, cy - h / 2 - margin * h
        m = np.float32([[f, 0, -x0 * f], [0, f, -y0 * f]])
        size = (int(round(t * (1 + 2 * margin))), int(round(t * self.aspect * (1 + 2 * margin))))
        return cv2.warpAffine(grey, m, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    @staticmethod
    def _segment(prob: np.ndarray, cx: float, cy: float, w: float, h: float) -> float | None:
        """Size [px] (square root of the area) of the target's region of the back-projection
        ``prob`` (uint8) around the box centred on (cx, cy) in ``prob``'s coordinates: the
        connected pixels under the centre above the midpoint of the box core's (inner half)
        and the surrounding ring's (out to twice the box) mean probability. None when the
        colours do not separate the target (core and ring closer than 20 of 255)."""
        H, W = prob.shape
        k = max(1, int(w / 6)) | 1
        p = cv2.blur(prob, (k, k)).astype(np.float32)
        a0, b0, a1, b1 = _clip(cx - w / 4, cy - h / 4, cx + w / 4, cy + h / 4, W, H)
        o0, q0, o1, q1 = _clip(cx - w, cy - h, cx + w, cy + h, W, H)
        if a1 <= a0 or b1 <= b0:
            return None
        core = float(p[b0:b1, a0:a1].mean())
        region = p[q0:q1, o0:o1]
        i0, j0, i1, j1 = _clip(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, W, H)
        inner_sum = float(p[j0:j1, i0:i1].sum())
        ring_n = region.size - (i1 - i0) * (j1 - j0)
        if ring_n <= 0:
            return None
        ring = (float(region.sum()) - inner_sum) / ring_n
        if core - ring < 20:
            return None
        mask = (region > 0.5 * (core + ring)).astype(np.uint8)
        n, lab, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        cl = lab[min(lab.shape[0] - 1, max(0, int(cy) - q0)), min(lab.shape[1] - 1, max(0, int(cx) - o0))]
        if cl == 0:
            return None
        return float(np.sqrt(stats[cl, cv2.CC_STAT_AREA]))

    def _match(
        self, grey: np.ndarray, template: np.ndarray, cx: float, cy: float, w: float,
        margin: float, scales: tuple[float, ...],
    ) -> tuple[float, float, float, float]:
        """Best (ncc, scale, cx, cy) of ``template`` within ``margin`` box sizes of (cx, cy),
        over the box widths ``w * scales``."""
        c = self.config
        best = (-2.0, 1.0, cx, cy)
        for s in scales:
            ws = w * s
            patch = self._patch(grey, cx, cy, ws, margin)
            if patch.shape[0] < template.shape[0] or patch.shape[1] < template.shape[1]:
                continue
            res = cv2.matchTemplate(patch, template, cv2.TM_CCOEFF_NORMED)
            _, v, _, loc = cv2.minMaxLoc(res)
            if v > best[0]:
                f = c.template_px / ws
                hs = ws * self.aspect
                best = (float(v), s, cx - ws / 2 - margin * ws + loc[0] / f + ws / 2,
                        cy - hs / 2 - margin * hs + loc[1] / f + hs / 2)
        return best

    def _face_scores(self, img: np.ndarray, cx: float, cy: float, w: float, base: float) -> np.ndarray:
        """The detector's scores of the crops ``base * rescale_scales`` times the box, centred."""
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        crops = []
        for s in self.config.rescale_scales:
            ws = w * base * s
            hs = ws * self.aspect
            fx, fy = CROP_PX / ws, CROP_PX / hs
            m = np.float32([[fx, 0, -(cx - ws / 2) * fx], [0, fy, -(cy - hs / 2) * fy]])
            crops.append(cv2.warpAffine(grey, m, (CROP_PX, CROP_PX), flags=cv2.INTER_LINEAR,
                                        borderMode=cv2.BORDER_REPLICATE))
        return np.asarray(self.detector.score(crops), dtype=float)

    def probability(self, frame_bgr: np.ndarray, region: tuple[int, int, int, int]) -> np.ndarray:
        """(h, w) uint8 P(target | colour) * 255 of ``region`` (x0, y0, x1, y1) of the frame."""
        x0, y0, x1, y1 = region
        return (self.lut()[self._index(frame_bgr[y0:y1, x0:x1])] * 255.0).astype(np.uint8)

    # -- one frame ----------------------------------------------------------------------
    def locate(
        self, frame_bgr: np.ndarray, cx: float, cy: float, w: float,
        exclude: tuple[tuple[int, int, int, int], ...] = (),
    ) -> tuple[float, float, float, float]:
        """Move a box of width ``w`` predicted at (cx, cy) onto the target.

        ``exclude``: (x, y, w, h) windows already claimed by other members this frame; they
        are zeroed in the back-projection (Multi-CAMSHIFT's masking, step 2).

        Returns (cx, cy, w, h) [px]; :attr:`last_ncc` and :attr:`last_density` hold the
        template match and the box's mean target probability (the member's confidence).
        The models adapt when the frame is confident (module docstring, step 3).
        """
        c = self.config
        img = frame_bgr
        H, W = img.shape[:2]
        h = w * self.aspect
        r = c.roi
        region = _clip(cx - r * w / 2 - 8, cy - r * h / 2 - 8, cx + r * w / 2 + 8, cy + r * h / 2 + 8, W, H)
        x0, y0, x1, y1 = region
        if x1 - x0 < 2 or y1 - y0 < 2:
            self.last_ncc = self.last_density = 0.0
            return cx, cy, w, h
        prob = self.probability(img, region)
        for ex, ey, ew, eh in exclude:
            prob[max(0, ey - y0) : max(0, ey + eh - y0), max(0, ex - x0) : max(0, ex + ew - x0)] = 0
        win = (int(cx - w / 2 - x0), int(cy - h / 2 - y0), max(2, int(w)), max(2, int(h)))
        _, win = cv2.meanShift(prob, win, self._criteria)
        ncx, ncy = win[0] + win[2] / 2 + x0, win[1] + win[3] / 2 + y0
        grey = self._grey(img)
        best = self._match(grey, self.template, ncx, ncy, w, c.search_margin, c.scales)
        ncc, s, tx, ty = best
        if ncc >= c.min_ncc:
            ncx, ncy, w = tx, ty, w * s
        if c.seg_rate > 0:
            seg = self._segment(prob, ncx - x0, ncy - y0, w, w * self.aspect)
            if seg is not None:
                if self._seg_ratio is None:
                    self._seg_ratio = seg / w
                else:
                    est = seg / self._seg_ratio
                    w = w * float(np.clip(1 + c.seg_rate * (est / w - 1), 0.97, 1.03))
        if c.anchor_rate > 0:  # step 5
            ancc, asc, _, _ = self._match(grey, self.anchor, ncx, ncy, w, c.anchor_margin, c.anchor_scales)
            self.last_anchor_ncc = ancc
            if ancc >= c.anchor_ncc:
                w = w * (1 + c.anchor_rate * (asc - 1))
        h = w * self.aspect
        bx0, by0, bx1, by1 = _clip(ncx - w / 2 - x0, ncy - h / 2 - y0, ncx + w / 2 - x0, ncy + h / 2 - y0,
                                   prob.shape[1], prob.shape[0])
        density = float(prob[by0:by1, bx0:bx1].mean()) / 255.0 if bx1 > bx0 and by1 > by0 else 0.0
        self.last_ncc, self.last_density = float(ncc), density
        if ncc >= c.update_ncc and c.template_rate > 0:
            a = c.template_rate
            self.template = (1 - a) * self.template + a * self._patch(grey, ncx, ncy, w)
        if density >= c.update_density and c.colour_rate > 0:
            a = c.colour_rate
            t, sur = self._histograms(img, ncx, ncy, w, h)
            self.h_target = (1 - a) * self.h_target + a * t
            self.h_surround = (1 - a) * self.h_surround + a * sur
        self._frames += 1
        if self.detector is not None and self._frames % c.rescale_every == 0:
            scores = self._face_scores(img, ncx, ncy, w, self._face_scale)
            k = int(np.argmax(scores))
            if scores[k] > self.detector.threshold + c.rescale_margin:
                w = w * (1 + c.rescale_rate * (c.rescale_scales[k] - 1))
                h = w * self.aspect
        return float(ncx), float(ncy), float(w), float(h)
