"""Elliptical head refinement: intensity gradient + colour histogram (Birchfield, CVPR 1998).

CamShift on skin colour loses a head that turns away (the back of the head has no skin)
and sizes its window by the amount of skin, not by the head. A member of Multi-CAMSHIFT can
therefore carry a :class:`HeadModel`: the colour histogram of its head ellipse learnt when
the member started. Each frame, :meth:`HeadModel.refine` searches a small neighbourhood of
the tracker's estimate (shifts within ``radius_px``, a few scales and aspect ratios) for the
ellipse maximising the sum of two normalised scores (S. Birchfield, "Elliptical head
tracking using intensity gradients and color histograms", CVPR 1998):

- **gradient**: the mean magnitude of the intensity gradient projected on the ellipse
  normal, sampled at ``n_perimeter`` points of its outline (the head's silhouette);
- **colour**: the histogram intersection between the model and the candidate's interior
  (``inner`` times the axes, as a rectangle so per-bin integral images give every
  candidate's histogram at once).

Both scores are divided by their maximum over the candidates before they are added, as in
the paper, so neither cue needs a hand-tuned scale.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import cv2
import numpy as np

from ntuhr_faces.errors import BadImage
from ntuhr_faces.skin import check_colour_image


@dataclass(frozen=True)
class HeadSearchConfig:
    """Parameters of the elliptical head search.

    radius_px : largest shift tried in x and y [px].
    scales, aspects : multiplicative changes of the axes tried (size, and width vs height).
    bins : colour histogram bins per BGR channel.
    n_perimeter : outline samples for the gradient score.
    inner : interior rectangle, as a fraction of the semi-axes, for the colour score.
    colour_weight : weight of the colour score (gradient weight 1).
    min_axis_px, max_axis_fraction : limits of the semi-axes [px] / of the image size.
    min_bin_fraction : model bins below this share are ignored (noise).
    aspect_range : limits of (b/a) relative to the aspect of the learnt ellipse (a head
        keeps its shape: without this, repeated small aspect changes flatten the ellipse).
    """

    radius_px: int = 7
    scales: tuple[float, ...] = (0.9, 1.0, 1.1)
    aspects: tuple[float, ...] = (0.9, 1.0, 1.1)
    bins: int = 8
    n_perimeter: int = 48
    inner: float = 0.75
    colour_weight: float = 0.8
    min_axis_px: float = 4.0
    max_axis_fraction: float = 0.45
    min_bin_fraction: float = 0.002
    aspect_range: tuple[float, float] = (0.7, 1.3)

    def __post_init__(self) -> None:
        if self.radius_px < 0:
            raise ValueError(f"radius_px {self.radius_px} must be >= 0")
        if not self.scales or not self.aspects or min(*self.scales, *self.aspects) <= 0:
            raise ValueError("scales and aspects must be non-empty and positive")
        if self.bins not in (2, 4, 8, 16, 32):
            raise ValueError(f"bins {self.bins} must be a power of two in 2..32")
        if self.n_perimeter < 8:
            raise ValueError(f"n_perimeter {self.n_perimeter} must be >= 8")
        if not (0.1 <= self.inner <= 1.0):
            raise ValueError(f"inner {self.inner} must lie in [0.1, 1]")
        if not (self.colour_weight >= 0):
            raise ValueError(f"colour_weight {self.colour_weight} must be >= 0")
        lo, hi = self.aspect_range
        if not (0 < lo <= 1.0 <= hi):
            raise ValueError(f"aspect_range {self.aspect_range} must satisfy 0 < lo <= 1 <= hi")
        if not (self.min_axis_px > 0 and 0 < self.max_axis_fraction <= 1):
            raise ValueError("axis limits must be positive (max_axis_fraction in (0, 1])")


class HeadModel:
    """A target's colour histogram and the ellipse search around an estimate."""

    def __init__(
        self, hist: np.ndarray, config: HeadSearchConfig | None = None, aspect: float = 1.2
    ):
        self.config = config or HeadSearchConfig()
        c = self.config
        if not (aspect > 0 and np.isfinite(aspect)):
            raise ValueError(f"head aspect {aspect} must be positive")
        self.aspect = float(aspect)  # b / a of the learnt ellipse
        h = np.asarray(hist, dtype=np.float64).ravel()
        if h.size != c.bins**3 or not np.all(np.isfinite(h)) or h.sum() <= 0:
            raise ValueError(f"head histogram must hold {c.bins ** 3} finite counts with a positive sum")
        h = h / h.sum()
        self._bins = np.flatnonzero(h > c.min_bin_fraction)
        if self._bins.size == 0:
            self._bins = np.array([int(np.argmax(h))])
        self._model = h[self._bins].astype(np.float32)
        self._lut = np.full(c.bins**3, -1, dtype=np.int32)
        self._lut[self._bins] = np.arange(self._bins.size, dtype=np.int32)
        ang = np.linspace(0.0, 2 * np.pi, c.n_perimeter, endpoint=False)
        self._ux, self._uy = np.cos(ang), np.sin(ang)

    @classmethod
    def learn(
        cls, frame_bgr: np.ndarray, box: tuple[float, float, float, float], config: HeadSearchConfig | None = None
    ) -> HeadModel:
        """Histogram of the ellipse inscribed in ``box`` (x, y, w, h) [px] of a BGR frame."""
        config = config or HeadSearchConfig()
        img = check_colour_image(frame_bgr, "head frame")
        x, y, w, h = (float(v) for v in box)
        if not (w >= 2 and h >= 2):
            raise BadImage(f"head box {box} is too small")
        mask = np.zeros(img.shape[:2], np.uint8)
        cv2.ellipse(mask, (int(x + w / 2), int(y + h / 2)), (int(w / 2), int(h / 2)), 0, 0, 360, 1, -1)
        idx = _bin_index(img, config.bins)[mask > 0]
        if idx.size == 0:
            raise BadImage(f"head box {box} lies outside the {img.shape[1]}x{img.shape[0]} frame")
        return cls(np.bincount(idx, minlength=config.bins**3), config, aspect=h / w)

    def refine(
        self,
        frame_bgr: np.ndarray,
        cx: float,
        cy: float,
        a: float,
        b: float,
        alternatives: tuple[tuple[float, float], ...] = (),
    ) -> tuple[float, float, float, float, float]:
        """Best ellipse (cx, cy, semi-axis x, semi-axis y) near the estimate, and its colour match.

        ``alternatives``: more centres (e.g. CamShift's answer besides the prediction) whose
        neighbourhoods join the same candidate set, so the two cues arbitrate between them.
        The last element is the raw histogram intersection of the winner in [0, 1], so a
        caller can tell a lost target (low colour agreement).
        """
        c = self.config
        full = check_colour_image(frame_bgr, "frame")
        FH, FW = full.shape[:2]
        if not all(np.isfinite(v) for v in (cx, cy, a, b)) or a <= 0 or b <= 0:
            raise ValueError(f"head estimate ({cx}, {cy}, {a}, {b}) must be finite with positive axes")
        # work in a region of interest around the estimate: every candidate fits inside
        starts = [(float(cx), float(cy))] + [
            (float(x), float(y)) for x, y in alternatives if np.isfinite(x) and np.isfinite(y)
        ]
        a_max = min(c.max_axis_fraction * FW, a * max(c.scales) * max(c.aspects))
        b_max = min(c.max_axis_fraction * FH, a_max * self.aspect * c.aspect_range[1])
        rx = int(np.ceil(a_max + c.radius_px + 2))
        ry = int(np.ceil(b_max + c.radius_px + 2))
        xs, ys = [p[0] for p in starts], [p[1] for p in starts]
        ox, oy = max(0, int(min(xs)) - rx), max(0, int(min(ys)) - ry)
        img = full[oy : min(FH, int(max(ys)) + ry + 1), ox : min(FW, int(max(xs)) + rx + 1)]
        if img.shape[0] < 3 or img.shape[1] < 3:
            return float(cx), float(cy), float(a), float(b), 0.0
        starts = [(x - ox, y - oy) for x, y in starts]
        H, W = img.shape[:2]
        g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
        gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
        li = self._lut[_bin_index(img, c.bins)]
        onehot = np.zeros((H + 1, W + 1, self._bins.size), np.float32)
        yy, xx = np.nonzero(li >= 0)
        onehot[yy + 1, xx + 1, li[yy, xx]] = 1.0
        integ = onehot.cumsum(0).cumsum(1)
        d = np.arange(-c.radius_px, c.radius_px + 1, dtype=float)
        DX, DY = (v.ravel() for v in np.meshgrid(d, d))
        CX = np.concatenate([x + DX for x, _ in starts])
        CY = np.concatenate([y + DY for _, y in starts])
        amax = c.max_axis_fraction * FW
        bmax = c.max_axis_fraction * FH
        cands, grad, col = [], [], []
        for s, asp in itertools.product(c.scales, c.aspects):
            aa = float(np.clip(a * s * asp, c.min_axis_px, amax))
            r = float(np.clip((b / asp) / (a * asp), self.aspect * c.aspect_range[0], self.aspect * c.aspect_range[1]))
            bb = float(np.clip(aa * r, c.min_axis_px, bmax))
            ccx, ccy = CX, CY
            px = np.clip((ccx[:, None] + aa * self._ux).astype(int), 0, W - 1)
            py = np.clip((ccy[:, None] + bb * self._uy).astype(int), 0, H - 1)
            nx, ny = self._ux / aa, self._uy / bb
            nn = np.hypot(nx, ny)
            grad.append(np.mean(np.abs(gx[py, px] * (nx / nn) + gy[py, px] * (ny / nn)), axis=1))
            x0 = np.clip((ccx - c.inner * aa).astype(int), 0, W)
            x1 = np.clip((ccx + c.inner * aa).astype(int) + 1, 0, W)
            y0 = np.clip((ccy - c.inner * bb).astype(int), 0, H)
            y1 = np.clip((ccy + c.inner * bb).astype(int) + 1, 0, H)
            area = np.maximum(1, (x1 - x0) * (y1 - y0))[:, None]
            hist = (integ[y1, x1] - integ[y0, x1] - integ[y1, x0] + integ[y0, x0]) / area
            col.append(np.minimum(hist, self._model).sum(axis=1))
            cands.append(np.stack([ccx, ccy, np.full_like(ccx, aa), np.full_like(ccx, bb)], axis=1))
        G, C = np.concatenate(grad), np.concatenate(col)
        score = G / (G.max() + 1e-9) + c.colour_weight * C / (C.max() + 1e-9)
        k = int(np.argmax(score))
        best = np.concatenate(cands)[k]
        return float(best[0] + ox), float(best[1] + oy), float(best[2]), float(best[3]), float(C[k])


def _bin_index(img: np.ndarray, bins: int) -> np.ndarray:
    shift = 8 - int(np.log2(bins))
    q = (img >> shift).astype(np.int32)
    return (q[..., 0] * bins + q[..., 1]) * bins + q[..., 2]
