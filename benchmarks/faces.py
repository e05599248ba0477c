#!/usr/bin/env python
"""Benchmark of ntuhr_faces against the issues' targets, baselines measured in the same run.

Figures (data read in place from $NTUHR_DATA/faces); written to benchmarks/results/faces.json:

- tracking, OTB one-pass protocol (first box given, never re-initialised) on every shared
  sequence (Girl 1-250, David, KiteSurf): success rate (IoU > 0.5), success AUC, precision at
  20 px and fps of ours (Multi-CAMSHIFT member with its adaptive appearance), the former
  skin + head tracker, the report's Multi-CAMSHIFT on the skin image (``PipelineConfig.report()``)
  and the node's default tracker (``PipelineConfig()``), OpenCV's CamShift sample (hue histogram of the first box) and
  ``cv2.TrackerMIL``, all in this run;
- identity: ORL images 1-5 enrolled / 6-10 tested and the mean and spread of 10 random 5/5
  splits, with the node's identity stage and with the closed-set PCA + SVM whose kernel and C
  are chosen by cross-validation on the enrolled half (``identify.GalleryIdentifier``); the report's background-masked eigenfaces on the fixed split; baseline eigenfaces +
  linear SVM; open-set: 30 people enrolled, the other 10 must be rejected as unknown;
- pose: CMU 4 views, 3-fold cross-subject (4 held-out subjects per fold), baseline
  eigenfaces + RBF SVM;
- face / non-face: Caltech split by person (5 of 17 people held out, with their offices),
  true-positive and false-positive rates apart, HOG + PCA + SVM (default, trained with
  mirrors, scale jitter and mined hard negatives) beside the report's grey-pattern eigenfaces
  and the former recipe (no mirrors, no mining, seed 0), the threshold also chosen by
  person-grouped cross-validation on the training people; and the former split
  (Faces_easy 201-300, shares one person);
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit  # noqa: E402

TARGETS = {"identity_orl_random_mean": 0.98, "pose": 0.85, "face_tpr_by_person": 0.98, "face_fpr_by_person_max": 0.01,
           "tracking_success": 0.75, "tracking_fps_320x240": 30.0, "fps_3_targets": 60.0}
FACE_SEEDS = 3  # fewest seeds of the by-person face / non-face figure (training randomness)
SEQUENCES = {"Girl": "girl_sequence", "David": "tracking/David", "KiteSurf": "tracking/KiteSurf"}
TRACKERS = ("adaptive", "multicamshift", "report", "pipeline", "opencv-camshift", "mil")  # report: PipelineConfig.report()


def tracking_benchmark(root: Path, skin, runs: int) -> dict:
    """Every shared sequence, every tracker, in this run (fps: median of ``runs``)."""
    from ntuhr_faces import datasets
    from ntuhr_faces.sequence import otb_scores, track_sequence

    out: dict = {}
    for name, rel in SEQUENCES.items():
        paths, truth = datasets.load_otb(root / rel)
        n = min(len(paths), len(truth))
        frames = [cv2.imread(str(p)) for p in paths[:n]]
        seq: dict = {"n_frames": n, "frame_size": [int(frames[0].shape[1]), int(frames[0].shape[0])]}
        for method in TRACKERS:
            rr = [track_sequence(frames, truth[0], skin, method) for _ in range(runs if method != "mil" else 1)]
            seq[method] = {**otb_scores(rr[0].boxes, truth[:n]), "fps": stats([r.fps for r in rr])}
        ours = seq["adaptive"]
        seq["ours_meets"] = {
            "success_rate": ours["success_rate"] >= TARGETS["tracking_success"],
            "auc_above_both_opencv": ours["success_auc"] > max(seq["mil"]["success_auc"],
                                                                seq["opencv-camshift"]["success_auc"]),
        }
        out[name] = seq
    return out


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
    from ntuhr_faces import evaluation
    from ntuhr_faces.face_model import train_from_data

    root = data_dir() / "faces"
    if not root.is_dir():
        print(json.dumps({"error": f"no face data at {root}: set NTUHR_DATA"}))
        return 2
    t_start = time.perf_counter()
    models = [train_from_data(root, np.random.default_rng(seed)) for seed in range(runs)]
    res: dict = {"targets": TARGETS, "data": str(root), "runs": runs}

    res["tracking_otb_one_pass"] = tracking_benchmark(root, models[0].skin, runs)

    ident = [evaluation.identity_fixed_split(m, root, np.random.default_rng(s)) for s, m in enumerate(models)]
    res["identity_orl_fixed_split"] = {
        "closed_set_accuracy": stats([r["closed_set_accuracy"] for r in ident]),
        "accuracy_with_unknown_rejection": stats([r["accuracy"] for r in ident]),
        "unknown_rate": stats([r["unknown_rate"] for r in ident]),
        "ms_per_face": stats([r["ms_per_face"] for r in ident]),
        "enrol_seconds_40_people": stats([r["enrol_seconds"] for r in ident]),
        "baseline_eigenfaces_linear_svm": evaluation.eigenfaces_linear_svm(root),
        "report_masked_eigenfaces_closed_set_accuracy": evaluation.identity_fixed_split(
            models[0], root, np.random.default_rng(0),
            bank=evaluation.report_identity_bank(root, np.random.default_rng(0)))["closed_set_accuracy"],
    }
    res["identity_orl_random_splits"] = evaluation.identity_random_splits(models[0], root, n_splits=10)
    res["identity_orl_cv_svm"] = evaluation.identity_cv_svm_random_splits(root, n_splits=10)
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
        "views": 4,
    }
    from ntuhr_faces.classifiers import report_face_config

    # 78 held-out faces: one face is 1.28 points of TPR, so this figure takes >= 3 seeds
    byp = [evaluation.face_nonface_by_person(root, np.random.default_rng(s)) for s in range(max(runs, FACE_SEEDS))]
    res["face_nonface_caltech_by_person"] = {
        k: stats([r[k] for r in byp]) for k in ("true_positive_rate", "false_positive_rate")
    }
    res["face_nonface_caltech_by_person"].update({
        "seeds": len(byp),
        "cross_validated_threshold_per_seed": [
            {k: r["cross_validated"][k] for k in ("threshold", "true_positive_rate", "false_positive_rate")}
            for r in byp],
        "pipeline_threshold_run0": byp[0]["at_threshold"]["pipeline"],
        "cross_validated_threshold": {
            k: stats([r["cross_validated"][k] for r in byp])
            for k in ("threshold", "true_positive_rate", "false_positive_rate", "cv_true_positive_rate",
                      "cv_false_positive_rate")},
        "cross_validated_run0": byp[0]["cross_validated"],
        "oracle_true_positive_rate_at_fpr_1pct_run0": byp[0]["oracle_true_positive_rate_at_fpr"],
        "n_test_faces": byp[0]["n_test_faces"], "n_test_nonfaces": byp[0]["n_test_nonfaces"],
        # what one test image is worth: a missed face moves the TPR by 1 / n_faces; 1 % of FPR
        # is this many non-face crops
        "tpr_step_one_face": 1.0 / byp[0]["n_test_faces"],
        "nonfaces_per_1pct_fpr": 0.01 * byp[0]["n_test_nonfaces"],
        "missed_test_faces_run0": round((1 - byp[0]["true_positive_rate"]) * byp[0]["n_test_faces"]),
        "false_positive_crops_run0": round(byp[0]["false_positive_rate"] * byp[0]["n_test_nonfaces"]),
        "test_people": byp[0]["test_people"],
    })
    from ntuhr_faces.detector_training import DetectorTraining

    res["face_nonface_caltech_by_person"]["recipe"] = {
        "training": DetectorTraining().to_dict(), "stage": models[0].face.config.to_dict()}

    def rates(r: dict) -> dict:
        cv = r["cross_validated"]
        return {"true_positive_rate": r["true_positive_rate"], "false_positive_rate": r["false_positive_rate"],
                "cv_threshold": cv["threshold"], "cv_threshold_true_positive_rate": cv["true_positive_rate"],
                "cv_threshold_false_positive_rate": cv["false_positive_rate"]}

    rep = evaluation.face_nonface_by_person(root, np.random.default_rng(0), detector_config=report_face_config())
    res["face_nonface_caltech_by_person"]["report_grey_pattern_eigenfaces_run0"] = rates(rep)
    # the reference, same run and seed: the former recipe (no mirrors, no mined negatives)
    former = evaluation.face_nonface_by_person(
        root, np.random.default_rng(0), training=DetectorTraining(mirror=False, hard_rounds=0))
    res["face_nonface_caltech_by_person"]["former_recipe_run0"] = rates(former)
    fnf = [evaluation.face_nonface(root, np.random.default_rng(s), m.face) for s, m in enumerate(models)]
    res["face_nonface_caltech_former_split_201_300"] = {
        k: stats([r[k] for r in fnf]) for k in ("accuracy", "true_positive_rate", "true_negative_rate")}
    res["speed_320x240_3_targets"] = fps_benchmark(models[0], runs)

    trk = res["tracking_otb_one_pass"]
    byp_s = res["face_nonface_caltech_by_person"]
    res["summary"] = {
        "identity_orl_random_mean": {"ours": res["identity_orl_cv_svm"]["mean"],
                                     "std": res["identity_orl_cv_svm"]["std"],
                                     "node_identity_bank": res["identity_orl_random_splits"]["mean"],
                                     "target": TARGETS["identity_orl_random_mean"],
                                     "baseline_fixed_split": res["identity_orl_fixed_split"]["baseline_eigenfaces_linear_svm"]},
        "pose": {"ours": res["pose_cmu_cross_subject"]["accuracy"]["median"], "target": TARGETS["pose"],
                 "baseline": base["accuracy"]},
        "face_by_person": {"tpr": byp_s["true_positive_rate"]["median"], "fpr": byp_s["false_positive_rate"]["median"],
                           "tpr_cv_threshold": byp_s["cross_validated_threshold"]["true_positive_rate"]["median"],
                           "fpr_cv_threshold": byp_s["cross_validated_threshold"]["false_positive_rate"]["median"],
                           "target_tpr": TARGETS["face_tpr_by_person"], "target_fpr_max": TARGETS["face_fpr_by_person_max"],
                           "meets_target_at_cv_threshold": bool(
                               byp_s["cross_validated_threshold"]["true_positive_rate"]["median"] >= TARGETS["face_tpr_by_person"]
                               and byp_s["cross_validated_threshold"]["false_positive_rate"]["median"]
                               <= TARGETS["face_fpr_by_person_max"]),
                           "former_recipe_tpr_cv_threshold": byp_s["former_recipe_run0"]["cv_threshold_true_positive_rate"],
                           "former_recipe_fpr_cv_threshold": byp_s["former_recipe_run0"]["cv_threshold_false_positive_rate"]},
        "tracking": {n: {"success_rate": t["adaptive"]["success_rate"], "success_auc": t["adaptive"]["success_auc"],
                         "mil_auc": t["mil"]["success_auc"], "opencv_camshift_auc": t["opencv-camshift"]["success_auc"],
                         "fps": t["adaptive"]["fps"]["median"], "mil_fps": t["mil"]["fps"]["median"],
                         "meets_success_target": t["ours_meets"]["success_rate"],
                         "auc_above_both_opencv": t["ours_meets"]["auc_above_both_opencv"]} for n, t in trk.items()},
        "fps_3_targets": {"ours": res["speed_320x240_3_targets"]["tracking_only"]["fps"]["median"],
                          "baseline_3_plain_camshift": res["speed_320x240_3_targets"]["baseline_3_plain_camshift"]["fps"]["median"],
                          "target": TARGETS["fps_3_targets"]},
    }
    res["seconds"] = round(time.perf_counter() - t_start, 1)
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        res["plot"] = str(plot(res["tracking_otb_one_pass"], args.out / "faces.png"))
    except Exception as exc:  # a plot is a convenience, the JSON is the result
        res["plot_error"] = str(exc)
    emit(res, name="faces")
    return 0


def plot(tracking: dict, path: Path) -> Path:
    """Success AUC and success rate per shared sequence, ours beside the OpenCV baselines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(tracking)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    x = np.arange(len(names))
    for ax, key in zip(axes, ("success_auc", "success_rate"), strict=True):
        for k, (method, label) in enumerate((("adaptive", "ours (Multi-CAMSHIFT, adaptive)"), ("mil", "cv2.TrackerMIL"),
                                             ("opencv-camshift", "OpenCV CamShift (first-box hue)"))):
            ax.bar(x + (k - 1) * 0.27, [tracking[n][method][key] for n in names], 0.27, label=label)
        if key == "success_rate":
            ax.axhline(TARGETS["tracking_success"], c="k", lw=1)
        ax.set_xticks(x, names)
        ax.set_ylim(0, 1.05)
        ax.set_title(key.replace("_", " ") + " (OTB one-pass)")
    axes[0].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


if __name__ == "__main__":
    sys.exit(main())
