"""The face-mask rule: a face box from row and column probability profiles (report 4.3).

A tracker window holds the face but also neck, hair gaps and some background. The rule
cuts the face out of the skin-probability image in five steps:

1. Binarise the probability inside the (slightly enlarged) window: ``B = prob >= thr``.
2. **Column profile** ``c(x) = sum_y B``: the face spans the contiguous run of columns
   around the peak where ``c(x) >= col_fraction * max(c)``.
3. **Row profile** over those columns ``r(y) = sum_x B``: the face top is the first row of
   the run around the peak where ``r(y) >= row_fraction * max(r)``.
4. The face bottom is the end of that run, but never more than ``max_aspect`` face widths
   below the top: the neck joins the face in skin colour and must be cut off. The column
   profile is then recomputed over the face rows alone (the neck inflated the middle
   columns of the first one) and the height cut again with the new width.
5. The grey-level crop of that box is histogram-equalised (``cv2.equalizeHist``) and
   resized to the classifiers' input size.

:func:`face_box` implements steps 1-4, :func:`normalise_crop` step 5.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ntuhr_faces.errors import BadImage


@dataclass(frozen=True)
class FaceMaskConfig:
    """Parameters of the face-mask rule.

    threshold : binarisation level of the probability (0..255).
    col_fraction, row_fraction : profile fractions of the peak that still count as face.
    max_aspect : largest face height / width.
    min_aspect : smallest face height / width (a short run is extended downwards).
    margin : the window is enlarged by this fraction on each side before profiling.
    min_pixels : fewer face pixels than this: no face (returns None).
    """

    threshold: int = 64
    col_fraction: float = 0.3
    row_fraction: float = 0.3
    max_aspect: float = 1.4
    min_aspect: float = 0.9
    margin: float = 0.15
    min_pixels: int = 20

    def __post_init__(self) -> None:
        if not (0 < self.threshold <= 255):
            raise ValueError(f"threshold {self.threshold} must lie in 1..255")
        for name in ("col_fraction", "row_fraction"):
            v = getattr(self, name)
            if not (0.0 < v < 1.0):
                raise ValueError(f"{name} {v} must lie in (0, 1)")
        if not (0 < self.min_aspect <= self.max_aspect):
            raise ValueError(
                f"aspect limits {self.min_aspect}..{self.max_aspect} must satisfy 0 < min <= max"
            )
        if not (0.0 <= self.margin <= 1.0):
            raise ValueError(f"margin {self.margin} must lie in [0, 1]")
        if self.min_pixels < 1:
            raise ValueError(f"min_pixels {self.min_pixels} must be positive")


def _run_around_peak(profile: np.ndarray, fraction: float) -> tuple[int, int]:
    """[start, stop) of the contiguous run containing argmax where profile >= fraction*max."""
    peak = int(np.argmax(profile))
    on = profile >= fraction * profile[peak]
    start = peak
    while start > 0 and on[start - 1]:
        start -= 1
    stop = peak + 1
    while stop < len(on) and on[stop]:
        stop += 1
    return start, stop


def face_box(
    prob: np.ndarray,
    window: tuple[int, int, int, int],
    config: FaceMaskConfig | None = None,
) -> tuple[int, int, int, int] | None:
    """Steps 1-4 of the face-mask rule.

    Parameters
    ----------
    prob : (H, W) uint8 skin probability.
    window : (x, y, w, h) tracker window [px].

    Returns
    -------
    (x, y, w, h) face box [px] in image coordinates, or None when the window holds fewer
    than ``min_pixels`` skin pixels.
    """
    c = config or FaceMaskConfig()
    p = np.asarray(prob)
    if p.ndim != 2 or p.size == 0:
        raise BadImage(f"probability must be a non-empty (H, W) array, got shape {p.shape}")
    H, W = p.shape
    x, y, w, h = (int(v) for v in window)
    mx, my = int(round(c.margin * w)), int(round(c.margin * h))
    x0, y0 = max(0, x - mx), max(0, y - my)
    x1, y1 = min(W, x + w + mx), min(H, y + h + my)
    if x1 <= x0 or y1 <= y0:
        return None
    b = p[y0:y1, x0:x1] >= c.threshold
    if int(b.sum()) < c.min_pixels:
        return None
    cols = b.sum(axis=0).astype(float)
    c0, c1 = _run_around_peak(cols, c.col_fraction)
    rows = b[:, c0:c1].sum(axis=1).astype(float)
    if rows.max() <= 0:
        return None
    r0, r1 = _run_around_peak(rows, c.row_fraction)
    # the neck biases the first column profile towards the middle: recompute it over the
    # face rows only (top .. top + max_aspect * width), then cut the height again
    band = b[r0 : min(r1, r0 + int(np.ceil(c.max_aspect * (c1 - c0))) + 1)]
    if band.any():
        c0, c1 = _run_around_peak(band.sum(axis=0).astype(float), c.col_fraction)
    fw = c1 - c0
    height = int(np.clip(r1 - r0, c.min_aspect * fw, c.max_aspect * fw))
    r1 = min(b.shape[0], r0 + max(1, height))
    return x0 + c0, y0 + r0, max(1, fw), max(1, r1 - r0)


def normalise_crop(
    gray: np.ndarray,
    box: tuple[int, int, int, int] | None = None,
    size: tuple[int, int] = (32, 32),
    equalize: bool = True,
) -> np.ndarray:
    """Step 5: the grey crop of ``box``, histogram-equalised, resized to ``size`` (w, h).

    Parameters
    ----------
    gray : (H, W) uint8 grey image (a colour (H, W, 3) BGR image is converted).
    box : (x, y, w, h) [px]; None takes the whole image.

    Returns
    -------
    (h, w) uint8 normalised face crop.
    """
    g = np.asarray(gray)
    if g.ndim == 3 and g.shape[2] == 3:
        g = cv2.cvtColor(g, cv2.COLOR_BGR2GRAY)
    if g.ndim != 2 or g.size == 0 or g.dtype != np.uint8:
        raise BadImage(f"crop source must be a non-empty uint8 image, got {g.dtype} {g.shape}")
    if box is not None:
        x, y, w, h = (int(v) for v in box)
        x0, y0 = max(0, x), max(0, y)
        x1, y1 = min(g.shape[1], x + w), min(g.shape[0], y + h)
        if x1 <= x0 or y1 <= y0:
            raise BadImage(f"crop box {box} lies outside the {g.shape[1]}x{g.shape[0]} image")
        g = g[y0:y1, x0:x1]
    g = cv2.resize(g, size, interpolation=cv2.INTER_AREA)
    return cv2.equalizeHist(g) if equalize else np.ascontiguousarray(g)
