#!/usr/bin/env python
"""Benchmark of ntuhr_faces against the issue's targets, baselines measured in the same run.

Figures (data read in place from $NTUHR_DATA/faces):

- identity: ORL images 1-5 enrolled / 6-10 tested (closed-set; and with unknown rejection),
  baseline eigenfaces + linear SVM; open-set: 30 people enrolled, the other 10 must be
  rejected as unknown;
- pose: CMU 4 views, 3-fold cross-subject (4 held-out subjects per fold), baseline
  eigenfaces + RBF SVM;
- face / non-face: Caltech Faces_easy 201-300 vs random crops of the second half of each
  non-face class (the detector is trained on the disjoint first parts);
- tracking: Girl sequence success rate (IoU > 0.5), Multi-CAMSHIFT with head refinement vs
  plain CamShift on CbCr skin;
- speed: 320x240 frames with 3 tracked targets (generated), tracking pipeline fps, with and
  without the classifier stages, vs 3 plain CamShift trackers.

Each figure is run ``--runs`` times (different seeds where randomness enters); the median
and the spread (min, max) are reported. JSON on stdout, a PNG under ``--out``.

    .venv/bin/python benchmarks/faces.py [--runs 3] [--out /tmp/ntuhr-bench] [--quick]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

TARGETS = {"identity": 0.95, "pose": 0.85, "face_nonface": 0.98, "girl": 0.8, "fps_3_targets": 60.0}


def stats(values: list[float]) -> dict:
    v = np.asarray(values, float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "runs": len(v)}


def fps_benchmark(model, runs: int, n_frames: int = 200) -> dict:
    from ntuhr_faces.pipeline import FacePipeline, PipelineConfig
    from ntuhr_faces.skin import SkinModel
    from ntuhr_faces.synthetic import render_blobs

    rng = np.random.default_rng(0)
    T = np.arange(n_frames)
    # three faces moving in separate bands (crossings are covered by the unit tests)
    paths = [
        np.stack([160 + 110 * np.sin(T / 25), 45 + 10 * np.sin(T / 7)], 1),
        np.stack([160 + 100 * np.cos(T / 30), 125 + 15 * np.sin(T / 10)], 1),
        np.stack([260 - 0.8 * T, 200 - 5 * np.cos(T / 9)], 1),
    ]
    frames = [render_blobs((240, 320), [tuple(p[t]) for p in paths], rng) for t in T]
    skin = SkinModel()

    def run_pipeline(m, cfg):
        pipe = FacePipeline(m, cfg, skin=skin)
        t0 = time.perf_counter()
        counts = []
        for f in frames:
            pipe.process(f)
            counts.append(len(pipe.last_tracks))
        return n_frames / (time.perf_counter() - t0), float(np.mean(np.array(counts[10:]) == 3))

    def run_camshift():
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 1.0)
        wins = [(int(p[0, 0]) - 14, int(p[0, 1]) - 18, 28, 36) for p in paths]
        t0 = time.perf_counter()
        for f in frames:
            prob = skin.probability(f)
            wins = [cv2.CamShift(prob, w, crit)[1] for w in wins]
        return n_frames / (time.perf_counter() - t0)

    out: dict = {}
    for name, m, cfg in (
        ("tracking_only", None, PipelineConfig()),
        ("with_classifiers_every_3", model, PipelineConfig(classify_every=3)),
        ("with_head_refinement", None, PipelineConfig(head_refine=True)),
    ):
        res = [run_pipeline(m, cfg) for _ in range(runs)]
        out[name] = {"fps": stats([r[0] for r in res]), "frames_with_3_tracks": res[0][1]}
    out["baseline_3_plain_camshift"] = {"fps": stats([run_camshift() for _ in range(runs)])}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("/tmp/ntuhr-bench"))
    ap.add_argument("--quick", action="store_true", help="one run, skip the retrained face detector")
    args = ap.parse_args(argv)
    runs = 1 if args.quick else max(1, args.runs)

    from ntuhr_bringup.datapath import data_dir
    from ntuhr_faces import datasets, evaluation
    from ntuhr_faces.model import train_from_data
    from ntuhr_faces.sequence import success_rate, track_sequence

    root = data_dir() / "faces"
    if not root.is_dir():
        print(json.dumps({"error": f"no face data at {root}: set NTUHR_DATA"}))
        return 2
    t_start = time.perf_counter()
    models = [train_from_data(root, np.random.default_rng(seed)) for seed in range(runs)]
    res: dict = {"targets": TARGETS, "data": str(root)}

    ident = [evaluation.identity_fixed_split(m, root, np.random.default_rng(s)) for s, m in enumerate(models)]
    res["identity_orl_fixed_split"] = {
        "closed_set_accuracy": stats([r["closed_set_accuracy"] for r in ident]),
        "accuracy_with_unknown_rejection": stats([r["accuracy"] for r in ident]),
        "unknown_rate": stats([r["unknown_rate"] for r in ident]),
        "ms_per_face": stats([r["ms_per_face"] for r in ident]),
        "enrol_seconds_40_people": stats([r["enrol_seconds"] for r in ident]),
        "baseline_eigenfaces_linear_svm": evaluation.eigenfaces_linear_svm(root),
    }
    opn = [evaluation.identity_open_set(m, root, np.random.default_rng(s)) for s, m in enumerate(models)]
    res["identity_orl_open_set_30_known_10_strangers"] = {
        "known_accuracy": stats([r["known_accuracy"] for r in opn]),
        "stranger_rejection": stats([r["stranger_rejection"] for r in opn]),
        "margin": opn[0]["margin"],
        "margin_curve_run0": opn[0]["margin_curve"],
    }
    pose = [evaluation.pose_cross_subject(root, np.random.default_rng(s)) for s in range(runs)]
    base = evaluation.pose_cross_subject(root, np.random.default_rng(0), baseline=True)
    res["pose_cmu_cross_subject"] = {
        "accuracy": stats([r["accuracy"] for r in pose]),
        "fold_accuracy_run0": pose[0]["fold_accuracy"],
        "baseline_eigenfaces_svm": base["accuracy"],
        "baseline_fold_accuracy": base["fold_accuracy"],
    }
    fnf = [evaluation.face_nonface(root, np.random.default_rng(s), m.face) for s, m in enumerate(models)]
    res["face_nonface_caltech"] = {k: stats([r[k] for r in fnf]) for k in ("accuracy", "true_positive_rate", "true_negative_rate")}
    res["face_nonface_caltech"]["n_faces"], res["face_nonface_caltech"]["n_nonfaces"] = fnf[0]["n_faces"], fnf[0]["n_nonfaces"]

    paths, truth = datasets.load_sequence(root / "girl_sequence" / "img", root / "girl_sequence" / "groundtruth_rect.txt")
    frames = [cv2.imread(str(p)) for p in paths]
    girl = {}
    for method in ("multicamshift", "camshift"):
        rr = [track_sequence(frames, truth[0], models[0].skin, method) for _ in range(runs)]
        girl[method] = {"success_rate": success_rate(rr[0].boxes, truth), "fps": stats([r.fps for r in rr])}
    res["girl_sequence"] = {"ours_multicamshift_head": girl["multicamshift"], "baseline_plain_camshift_cbcr": girl["camshift"],
                            "frame_size": [int(frames[0].shape[1]), int(frames[0].shape[0])]}
    res["speed_320x240_3_targets"] = fps_benchmark(models[0], runs)

    ours = {
        "identity": res["identity_orl_fixed_split"]["closed_set_accuracy"]["median"],
        "pose": res["pose_cmu_cross_subject"]["accuracy"]["median"],
        "face_nonface": res["face_nonface_caltech"]["accuracy"]["median"],
        "girl": res["girl_sequence"]["ours_multicamshift_head"]["success_rate"],
        "fps_3_targets": res["speed_320x240_3_targets"]["tracking_only"]["fps"]["median"],
    }
    baselines = {
        "identity": res["identity_orl_fixed_split"]["baseline_eigenfaces_linear_svm"],
        "pose": res["pose_cmu_cross_subject"]["baseline_eigenfaces_svm"],
        "girl": res["girl_sequence"]["baseline_plain_camshift_cbcr"]["success_rate"],
        "fps_3_targets": res["speed_320x240_3_targets"]["baseline_3_plain_camshift"]["fps"]["median"],
    }
    res["summary"] = {
        k: {"ours": ours[k], "target": TARGETS[k], "meets_target": bool(ours[k] >= TARGETS[k]),
            "baseline": baselines.get(k), "ratio_to_baseline": (ours[k] / baselines[k]) if baselines.get(k) else None}
        for k in TARGETS
    }
    res["seconds"] = round(time.perf_counter() - t_start, 1)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        res["plot"] = str(plot(res["summary"], args.out / "faces.png"))
    except Exception as exc:  # a plot is a convenience, the JSON is the result
        res["plot_error"] = str(exc)
    print(json.dumps(res, indent=1, sort_keys=True))
    return 0


def plot(summary: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k in summary if k != "fps_3_targets"]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [4, 1]})
    x = np.arange(len(keys))
    ax.bar(x - 0.2, [summary[k]["ours"] for k in keys], 0.4, label="ntuhr_faces")
    ax.bar(x + 0.2, [summary[k]["baseline"] or 0 for k in keys], 0.4, label="baseline")
    ax.scatter(x, [summary[k]["target"] for k in keys], marker="_", s=800, c="k", label="target")
    ax.set_xticks(x, keys)
    ax.set_ylim(0, 1.05)
    ax.legend(loc="lower right")
    ax.set_title("accuracy / success rate")
    f = summary["fps_3_targets"]
    ax2.bar([0, 1], [f["ours"], f["baseline"] or 0], color=["C0", "C1"])
    ax2.axhline(f["target"], c="k")
    ax2.set_xticks([0, 1], ["ours", "3 x CamShift"])
    ax2.set_title("fps, 320x240, 3 targets")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


if __name__ == "__main__":
    sys.exit(main())
