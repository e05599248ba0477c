"""Single-target sequence tracking for evaluation (``ntuhr faces track``, the benchmark).

The OTB one-pass protocol (Wu, Lim, Yang, CVPR 2013): :func:`track_sequence` starts from the
first truth box and then tracks alone, never re-initialised, with one of

- ``"adaptive"`` (default): a Multi-CAMSHIFT member carrying its own adaptive appearance
  (:mod:`ntuhr_faces.appearance`: target-vs-surround colour back-projection moved by
  mean shift, grey template for size, both updated from confident frames);
- ``"multicamshift"``: a member on the shared skin probability with an elliptical head model
  (:mod:`ntuhr_faces.head`), detection of new members off;
- ``"report"``: the tracker of ``PipelineConfig.report()``, Multi-CAMSHIFT as the report's
  section 4 describes it: one member on the shared skin probability, no head model, a
  divergent member's position, size and velocity discarded (step 4) and the member
  re-initialised on the nearest skin blob, removed after ``max_missed_frames`` (its last
  box is kept from then on);
- ``"pipeline"``: the same with the tracker of ``PipelineConfig()`` (what the faces node runs
  by default: a divergent member coasts on its velocity and keeps its size);
- ``"camshift"``: plain ``cv2.CamShift`` on the CbCr skin probability;
- ``"opencv-camshift"``: OpenCV's CamShift sample, a hue histogram learnt from the first box
  (the baseline "skin model from the first box");
- ``"mil"``: ``cv2.TrackerMIL`` (Babenko et al., CVPR 2009), the OTB reference tracker.

:func:`otb_scores` gives the protocol's figures: success rate (IoU > 0.5), the success
curve's area (mean success over IoU thresholds 0, 0.05, ..., 1) and precision at 20 px.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ntuhr_faces.appearance import AppearanceConfig, AppearanceModel, FaceScorer
from ntuhr_faces.camshift import MultiCamShift, MultiCamShiftConfig, iou
from ntuhr_faces.head import HeadModel, HeadSearchConfig
from ntuhr_faces.skin import SkinModel, check_colour_image

METHODS = ("adaptive", "multicamshift", "report", "pipeline", "camshift", "opencv-camshift", "mil")
SKIN_METHODS = ("multicamshift", "report", "pipeline", "camshift")  # the methods that need a skin model


@dataclass(frozen=True)
class SequenceResult:
    boxes: np.ndarray  # (N, 4) x, y, w, h [px]
    seconds: float  # tracking time for frames 2..N (decoding excluded)

    @property
    def fps(self) -> float:
        n = len(self.boxes) - 1
        return float(n / self.seconds) if self.seconds > 0 and n > 0 else 0.0


def is_grey(frame: np.ndarray) -> bool:
    """True when a BGR frame carries no colour (all three channels equal)."""
    f = np.asarray(frame)
    return bool(np.array_equal(f[..., 0], f[..., 1]) and np.array_equal(f[..., 1], f[..., 2]))


def track_sequence(
    frames: Sequence[np.ndarray],
    init_box: Sequence[float],
    skin: SkinModel | None = None,
    method: str = "adaptive",
    tracker: MultiCamShiftConfig | None = None,
    head: HeadSearchConfig | None = None,
    appearance: AppearanceConfig | None = None,
    detector: FaceScorer | None = None,
) -> SequenceResult:
    """Track one target through ``frames`` (BGR uint8) from ``init_box`` (x, y, w, h).

    ``skin`` is needed by the skin methods (``SKIN_METHODS``) only; ``detector`` (a face
    detector, e.g. ``FaceModel.face``) lets ``adaptive`` re-estimate the box size (appearance.py,
    step 4).
    """
    if method not in METHODS:
        raise ValueError(f"method {method!r} must be one of {METHODS}")
    if len(frames) == 0:
        raise ValueError("no frames to track")
    x, y, w, h = (float(v) for v in init_box)
    if not (w > 0 and h > 0):
        raise ValueError(f"initial box {tuple(init_box)} must have positive width and height")
    first = check_colour_image(frames[0], "frame 1")
    boxes = [(x, y, w, h)]
    if method in SKIN_METHODS and skin is None:
        raise ValueError(f"method {method!r} needs a skin model")
    if method == "adaptive":
        mc = MultiCamShift(tracker or MultiCamShiftConfig(velocity_gain=0.0, max_missed_frames=10**6))
        tid = mc.add((x, y, w, h), appearance=AppearanceModel(first, (x, y, w, h), appearance, detector))
        return _run_members(mc, tid, frames, (x, y, w, h), None)
    if method in ("report", "pipeline"):
        from ntuhr_faces.pipeline import PipelineConfig  # the classifier stages: imported only here

        cfg = PipelineConfig.report() if method == "report" else PipelineConfig()
        mc = MultiCamShift(tracker or cfg.tracker)
        tid = mc.add((x, y, w, h))
        return _run_members(mc, tid, frames, (x, y, w, h), skin)
    if method == "opencv-camshift":
        return _opencv_camshift(frames, (x, y, w, h))
    if method == "mil":
        return _mil(frames, (x, y, w, h))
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
    return _run_members(mc, tid, frames, (x, y, w, h), skin)


def _run_members(mc: MultiCamShift, tid: int, frames, box, skin: SkinModel | None) -> SequenceResult:
    """Step ``mc`` through frames 2..N and keep member ``tid``'s box (its last one while lost).

    Without a skin model the shared probability image is empty: only members with their own
    appearance move.
    """
    boxes, last = [box], box
    empty = None
    t0 = time.perf_counter()
    for f in frames[1:]:
        if skin is not None:
            prob = skin.probability(f)
        else:
            if empty is None or empty.shape != f.shape[:2]:
                empty = np.zeros(f.shape[:2], np.uint8)
            prob = empty
        tracks = mc.step(prob, detect=False, frame=f)
        mine = [t for t in tracks if t.track_id == tid]
        if mine:
            last = tuple(float(v) for v in mine[0].box)
        boxes.append(last)
    return SequenceResult(np.asarray(boxes), time.perf_counter() - t0)


def _opencv_camshift(frames, box) -> SequenceResult:
    """OpenCV's camshift sample: 16-bin hue histogram of the first box (pixels with S >= 60,
    V in 32..255), back-projected and tracked by ``cv2.CamShift``."""
    x, y, w, h = (int(round(v)) for v in box)
    win = (x, y, max(1, w), max(1, h))
    hsv = cv2.cvtColor(frames[0], cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, (0, 60, 32), (180, 255, 255))
    roi = (slice(max(0, y), y + h), slice(max(0, x), x + w))
    hist = cv2.calcHist([hsv[roi]], [0], mask[roi], [16], [0, 180])
    cv2.normalize(hist, hist, 0, 255, cv2.NORM_MINMAX)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 1.0)
    boxes = [tuple(float(v) for v in box)]
    t0 = time.perf_counter()
    for f in frames[1:]:
        hsv = cv2.cvtColor(f, cv2.COLOR_BGR2HSV)
        prob = cv2.calcBackProject([hsv], [0], hist, [0, 180], 1)
        prob &= cv2.inRange(hsv, (0, 60, 32), (180, 255, 255))
        _, new = cv2.CamShift(prob, win, crit)
        if new[2] > 0 and new[3] > 0:
            win = new
        boxes.append(tuple(float(v) for v in win))
    return SequenceResult(np.asarray(boxes), time.perf_counter() - t0)


def _mil(frames, box) -> SequenceResult:
    """``cv2.TrackerMIL`` with its default parameters (no model file); its last box is kept
    on frames where it reports a failure."""
    t = cv2.TrackerMIL_create()
    t.init(frames[0], tuple(int(round(v)) for v in box))
    boxes = [tuple(float(v) for v in box)]
    t0 = time.perf_counter()
    for f in frames[1:]:
        ok, b = t.update(f)
        boxes.append(tuple(float(v) for v in b) if ok else boxes[-1])
    return SequenceResult(np.asarray(boxes), time.perf_counter() - t0)


IOU_THRESHOLDS = np.linspace(0.0, 1.0, 21)  # the OTB success curve's thresholds


def otb_scores(boxes: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """The one-pass figures of ``boxes`` against ``truth`` (both (N, 4) x, y, w, h [px]).

    success_rate : share of frames with IoU > 0.5;
    success_auc : mean over IoU thresholds 0, 0.05, ..., 1 of the share of frames above it;
    precision_20px : share of frames whose box centre lies within 20 px of the truth's.
    Frames the tracker gave no box for count as failures.
    """
    truth = np.asarray(truth, dtype=float)
    boxes = np.asarray(boxes, dtype=float)
    n = len(truth)
    if n == 0 or truth.ndim != 2 or truth.shape[1] != 4:
        raise ValueError(f"truth must be a non-empty (N, 4) array, got {truth.shape}")
    m = min(n, len(boxes))
    ious = np.zeros(n)
    dist = np.full(n, np.inf)
    for k in range(m):
        ious[k] = iou(tuple(boxes[k]), tuple(truth[k]))
        d = (boxes[k, :2] + boxes[k, 2:] / 2) - (truth[k, :2] + truth[k, 2:] / 2)
        dist[k] = float(np.hypot(*d))
    return {
        "success_rate": float(np.mean(ious > 0.5)),
        "success_auc": float(np.mean([np.mean(ious > t) for t in IOU_THRESHOLDS])),
        "precision_20px": float(np.mean(dist <= 20.0)),
    }


def success_rate(boxes: np.ndarray, truth: np.ndarray, threshold: float = 0.5) -> float:
    """Share of frames with IoU(box, truth) > threshold (frames beyond either end: failures)."""
    n = len(truth)
    if n == 0:
        raise ValueError("no truth boxes")
    hits = sum(1 for k in range(min(n, len(boxes))) if iou(tuple(boxes[k]), tuple(truth[k])) > threshold)
    return hits / n
