"""Single-target sequence tracking for evaluation (``ntuhr faces track``, the benchmark).

:func:`track_sequence` initialises from the first truth box and then tracks alone, with
either

- ``"multicamshift"``: a Multi-CAMSHIFT member started on the box with an elliptical head
  model (:mod:`ntuhr_faces.head`) on the skin probability, detection of new members off;
- ``"camshift"``: the baseline, plain ``cv2.CamShift`` on the CbCr skin probability.

:func:`success_rate` is the share of frames whose box overlaps the truth with IoU > 0.5.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ntuhr_faces.camshift import MultiCamShift, MultiCamShiftConfig, iou
from ntuhr_faces.head import HeadModel, HeadSearchConfig
from ntuhr_faces.skin import SkinModel, check_colour_image

METHODS = ("multicamshift", "camshift")


@dataclass(frozen=True)
class SequenceResult:
    boxes: np.ndarray  # (N, 4) x, y, w, h [px]
    seconds: float  # tracking time for frames 2..N (decoding excluded)

    @property
    def fps(self) -> float:
        n = len(self.boxes) - 1
        return float(n / self.seconds) if self.seconds > 0 and n > 0 else 0.0


def track_sequence(
    frames: Sequence[np.ndarray],
    init_box: Sequence[float],
    skin: SkinModel,
    method: str = "multicamshift",
    tracker: MultiCamShiftConfig | None = None,
    head: HeadSearchConfig | None = None,
) -> SequenceResult:
    """Track one target through ``frames`` (BGR uint8) from ``init_box`` (x, y, w, h)."""
    if method not in METHODS:
        raise ValueError(f"method {method!r} must be one of {METHODS}")
    if len(frames) == 0:
        raise ValueError("no frames to track")
    x, y, w, h = (float(v) for v in init_box)
    if not (w > 0 and h > 0):
        raise ValueError(f"initial box {tuple(init_box)} must have positive width and height")
    first = check_colour_image(frames[0], "frame 1")
    boxes = [(x, y, w, h)]
    if method == "camshift":
        win = (int(round(x)), int(round(y)), max(1, int(round(w))), max(1, int(round(h))))
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 1.0)
        t0 = time.perf_counter()
        for f in frames[1:]:
            _, new = cv2.CamShift(skin.probability(f), win, crit)
            if new[2] > 0 and new[3] > 0:
                win = new
            boxes.append(tuple(float(v) for v in win))
        return SequenceResult(np.asarray(boxes), time.perf_counter() - t0)
    mc = MultiCamShift(tracker or MultiCamShiftConfig(velocity_gain=0.0))
    tid = mc.add((x, y, w, h), HeadModel.learn(first, (x, y, w, h), head))
    last = (x, y, w, h)
    t0 = time.perf_counter()
    for f in frames[1:]:
        tracks = mc.step(skin.probability(f), detect=False, frame=f)
        mine = [t for t in tracks if t.track_id == tid]
        if mine:
            last = tuple(float(v) for v in mine[0].box)
        boxes.append(last)
    return SequenceResult(np.asarray(boxes), time.perf_counter() - t0)


def success_rate(boxes: np.ndarray, truth: np.ndarray, threshold: float = 0.5) -> float:
    """Share of frames with IoU(box, truth) > threshold (frames beyond either end: failures)."""
    n = len(truth)
    if n == 0:
        raise ValueError("no truth boxes")
    hits = sum(1 for k in range(min(n, len(boxes))) if iou(tuple(boxes[k]), tuple(truth[k])) > threshold)
    return hits / n
