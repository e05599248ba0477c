"""Middlebury-style evaluation: load a stereo set, score a disparity map, time a matcher.

A set folder holds ``meta.json`` (``left``, ``right``, ``gt``, ``gt_scale``, ``gt_invalid``,
``ndisp``), the colour pair, the left ground truth and ``mask_all.png`` /
``mask_nonocc.png`` (255 = counted), the layout of ``../shared/data/stereo/<set>/``.
Where meta.json names Middlebury's own v2 masks (``mask_nonocc_official``,
``mask_all_official``, ``mask_disc_official``; palette PNGs, read as greyscale, 255 =
counted) they are used instead and the set says ``masks == "official"``; otherwise the
masks are derived from the ground truth (``"derived"``) and no discontinuity region exists.

Metric: bad-k = percentage of masked pixels with ``|d - gt| > k`` px; pixels without an
estimate (NaN) count as bad.

A set smaller than its source (Motorcycle here is Middlebury 2014's 2964 px wide pair at 1/4
size) says so in :attr:`StereoSet.label`: one pixel of disparity there is four at full size,
so its bad-1 is about the published tables' bad-4.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ntuhr_vision.errors import InvalidImageError


@dataclass(frozen=True)
class StereoSet:
    """One evaluation pair: RGB images, ground truth [px] (NaN unknown) and masks."""

    name: str
    left: np.ndarray  # (H, W, 3) uint8 RGB
    right: np.ndarray
    gt: np.ndarray  # (H, W) float32 [px], NaN = unknown
    mask_all: np.ndarray  # (H, W) bool
    mask_nonocc: np.ndarray  # (H, W) bool
    ndisp: int
    masks: str = "derived"  #: "official" (Middlebury's v2 masks) or "derived" (from the ground truth)
    mask_disc: np.ndarray | None = None  #: (H, W) bool, near depth discontinuities (official only)
    downsampled: int = 1  #: the pair is its source at 1/downsampled size
    label: str = ""  #: the name, with the size it is at when that is not the source's



def _read_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InvalidImageError(f"cannot read image {path}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _read_mask(path: Path, official: bool = False) -> np.ndarray:
    """255 = counted. Middlebury's disc.png also holds 128 (non-occluded, away from
    discontinuities) and 0: only 255 counts there."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InvalidImageError(f"cannot read mask {path}")
    return img == 255 if official else img > 127


# Width [px] of the full-size source of sets that are shipped smaller (Middlebury 2014).
_SOURCE_WIDTH = {"motorcycle": 2964}


def load_set(folder: str | Path) -> StereoSet:
    """Read a set folder (see the module docstring)."""
    folder = Path(folder)
    meta_path = folder / "meta.json"
    if not meta_path.is_file():
        raise InvalidImageError(f"{folder} has no meta.json: not a stereo set folder")
    meta = json.loads(meta_path.read_text())
    left = _read_rgb(folder / meta.get("left", "left.png"))
    right = _read_rgb(folder / meta.get("right", "right.png"))
    gt_path = folder / meta["gt"]
    if gt_path.suffix == ".npz":
        with np.load(gt_path) as z:
            gt = z[z.files[0]].astype(np.float32)
    elif gt_path.suffix == ".npy":
        gt = np.load(gt_path).astype(np.float32)
    else:
        raw = cv2.imread(str(gt_path), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise InvalidImageError(f"cannot read ground truth {gt_path}")
        gt = raw.astype(np.float32)
    invalid = str(meta.get("gt_invalid", "0"))
    bad = ~np.isfinite(gt) if invalid == "inf" else (gt == float(invalid)) | ~np.isfinite(gt)
    gt = np.where(bad, np.nan, gt / float(meta.get("gt_scale", 1))).astype(np.float32)
    official = all(meta.get(f"mask_{k}_official") for k in ("nonocc", "all"))
    if official:
        mask_all = _read_mask(folder / meta["mask_all_official"], True)
        mask_nonocc = _read_mask(folder / meta["mask_nonocc_official"], True)
        disc = meta.get("mask_disc_official")
        mask_disc = _read_mask(folder / disc, True) if disc else None
    else:
        mask_all = _read_mask(folder / "mask_all.png") if (folder / "mask_all.png").exists() else ~bad
        mask_nonocc = (_read_mask(folder / "mask_nonocc.png")
                       if (folder / "mask_nonocc.png").exists() else mask_all)
        mask_disc = None
    if left.shape != right.shape or gt.shape != left.shape[:2]:
        raise InvalidImageError(f"{folder}: image and ground-truth sizes differ")
    for m in (mask_all, mask_nonocc) + ((mask_disc,) if mask_disc is not None else ()):
        if m.shape != gt.shape:
            raise InvalidImageError(f"{folder}: a mask is {m.shape[1]}x{m.shape[0]}, the images "
                                    f"{gt.shape[1]}x{gt.shape[0]}")
    ndisp = int(meta.get("ndisp", int(np.nanmax(gt)) + 1))
    name = meta.get("name", folder.name)
    src = meta.get("source_width", _SOURCE_WIDTH.get(name))
    down = max(1, round(int(src) / left.shape[1])) if src else 1
    label = name if down == 1 else f"{name} (1/{down} size: bad-1 here is about bad-{down} at full size)"
    return StereoSet(name, left, right, gt, mask_all & ~bad, mask_nonocc & ~bad, ndisp,
                     masks="official" if official else "derived",
                     mask_disc=None if mask_disc is None else mask_disc & ~bad,
                     downsampled=down, label=label)


def bad_pixels(disp: np.ndarray, gt: np.ndarray, mask: np.ndarray, threshold: float = 1.0) -> float:
    """Percentage of ``mask`` pixels with ``|disp - gt| > threshold`` (NaN estimates are bad)."""
    if disp.shape != gt.shape or mask.shape != gt.shape:
        raise InvalidImageError(f"disparity {disp.shape}, gt {gt.shape}, mask {mask.shape} differ")
    n = int(mask.sum())
    if n == 0:
        raise InvalidImageError("the evaluation mask is empty")
    err = np.abs(disp[mask] - gt[mask])
    return float(100.0 * np.count_nonzero(~(err <= threshold)) / n)


def score(disp: np.ndarray, s: StereoSet, mask: np.ndarray | None = None) -> dict:
    """bad1_nonocc, bad1_all, bad1_disc (official masks only), bad2_nonocc [%] of a disparity
    map on a set, and which masks they were counted on (``masks``).

    ``mask`` (H, W) bool, optional: count only these pixels too (to score two matchers on
    the same pixels, e.g. without a band one of them leaves empty)."""
    keep = np.ones(s.gt.shape, bool) if mask is None else mask
    out: dict = {
        "bad1_nonocc": round(bad_pixels(disp, s.gt, s.mask_nonocc & keep, 1.0), 3),
        "bad1_all": round(bad_pixels(disp, s.gt, s.mask_all & keep, 1.0), 3),
    }
    if s.mask_disc is not None:
        out["bad1_disc"] = round(bad_pixels(disp, s.gt, s.mask_disc & keep, 1.0), 3)
    out["bad2_nonocc"] = round(bad_pixels(disp, s.gt, s.mask_nonocc & keep, 2.0), 3)
    out["masks"] = s.masks
    return out


def time_ms(fn: Callable[[], object], runs: int = 5, warmup: int = 1) -> dict[str, float]:
    """Wall time [ms] of ``fn()`` over ``runs`` runs after ``warmup`` runs: median, min, max,
    and the median process CPU time (``cpu_median``; on a shared machine the wall time
    includes waiting for a core, the CPU time does not)."""
    for _ in range(warmup):
        fn()
    samples, cpu = [], []
    for _ in range(max(1, runs)):
        c = time.process_time()
        t = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t) * 1e3)
        cpu.append((time.process_time() - c) * 1e3)
    return {"median": statistics.median(samples), "min": min(samples), "max": max(samples),
            "cpu_median": statistics.median(cpu), "runs": len(samples)}


def resized_pair(s: StereoSet, size: tuple[int, int] = (320, 240)) -> tuple[np.ndarray, np.ndarray]:
    """The set's pair resized to ``size`` (W, H) for the fixed-size timing."""
    return (cv2.resize(s.left, size, interpolation=cv2.INTER_AREA),
            cv2.resize(s.right, size, interpolation=cv2.INTER_AREA))
