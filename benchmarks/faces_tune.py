#!/usr/bin/env python
"""Choose the adaptive tracker's parameters on the declared tuning subset alone: Girl 1-250.

A small grid over the ``AppearanceConfig`` parameters that shape the tracker (template width,
the size pull, the model update rates, the colour quantisation) is scored on Girl frames
1-250 with the OTB one-pass protocol (first box given, never re-initialised). The point with
the highest success rate (ties: the higher success AUC, then the earlier grid point) is
reported; David and KiteSurf are not read. benchmarks/faces.py then reports the chosen point
on every shared sequence. Written to benchmarks/results/faces_tune.json.

    .venv/bin/python benchmarks/faces_tune.py
"""

from __future__ import annotations

import itertools
import sys
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit  # noqa: E402

TUNING_SEQUENCE = "girl_sequence"  # Girl frames 1-250, the only frames of it shared
GRID = {
    "template_px": (12, 16, 24),
    "seg_rate": (0.02, 0.05, 0.1),
    "rate": (0.02, 0.05, 0.1),  # template_rate and colour_rate together
    "bits": (4, 5),
}


def main() -> int:
    from ntuhr_bringup.datapath import data_dir
    from ntuhr_faces import datasets
    from ntuhr_faces.appearance import AppearanceConfig
    from ntuhr_faces.sequence import otb_scores, track_sequence

    root = data_dir() / "faces" / TUNING_SEQUENCE
    if not root.is_dir():
        print(f"no tuning sequence at {root}: set NTUHR_DATA", file=sys.stderr)
        return 2
    paths, truth = datasets.load_otb(root)
    n = min(len(paths), len(truth))
    frames = [cv2.imread(str(p)) for p in paths[:n]]
    t0 = time.perf_counter()
    points = []
    for tpx, seg, rate, bits in itertools.product(*GRID.values()):
        cfg = AppearanceConfig(template_px=tpx, seg_rate=seg, template_rate=rate, colour_rate=rate, bits=bits)
        r = track_sequence(frames, truth[0], None, "adaptive", appearance=cfg)
        s = otb_scores(r.boxes, truth[:n])
        points.append({"template_px": tpx, "seg_rate": seg, "rate": rate, "bits": bits,
                       "success_rate": s["success_rate"], "success_auc": s["success_auc"]})
    best = max(range(len(points)), key=lambda k: (points[k]["success_rate"], points[k]["success_auc"], -k))
    default = AppearanceConfig()
    res = {
        "tuning_subset": f"{TUNING_SEQUENCE} frames 1-{n}",
        "criterion": "success rate (IoU > 0.5) on the tuning subset; ties: success AUC",
        "grid": {k: list(v) for k, v in GRID.items()},
        "points": points,
        "chosen": points[best],
        "previous_default": {"template_px": default.template_px, "seg_rate": default.seg_rate,
                             "rate": default.template_rate, "bits": default.bits},
        "n_frames": n,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    emit(res, name="faces_tune")
    return 0


if __name__ == "__main__":
    sys.exit(main())
