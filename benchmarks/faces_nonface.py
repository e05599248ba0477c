#!/usr/bin/env python
"""Face / non-face recipe choice by cross-validation on the training people (issue 14).

Caltech ``Faces_easy`` split by person (``evaluation.face_nonface_by_person``: 5 of 17 people
held out with their offices). Every candidate below (patch normalisation, PCA size, SVM C,
shifted face boxes) is trained with seeds 0..``--seeds``-1. The choice uses the training
people alone: 3-fold cross-validation by person, the threshold the lowest with a pooled
held-out FPR <= 1 %; the candidate with the highest mean cross-validated TPR at that
threshold wins, ties broken by the mean partial AUC over FPR 0..1 %
(``evaluation.partial_auc``). The held-out people's figures of every candidate are reported
beside, never used for the choice; ``current`` (the recipe before this run's candidates)
is the same-run reference.

    .venv/bin/python benchmarks/faces_nonface.py [--seeds 3]

Writes benchmarks/results/faces_nonface.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit  # noqa: E402

# name -> (stage overrides of the HOG default, training-recipe overrides); declared before
# the run, each one a standard step of PCA face detection or its training
CANDIDATES: dict[str, tuple[dict, dict]] = {
    "current": ({}, {}),
    "illumination_plane": ({"illumination": "plane"}, {}),
    "illumination_clahe": ({"illumination": "clahe"}, {}),
    "pca_30": ({"n_components": 30}, {}),
    "pca_100": ({"n_components": 100}, {}),
    "svm_C_1": ({"C": 1.0}, {}),
    "box_jitter_2": ({}, {"box_jitter": 2}),
}


def run_candidate(root: Path, stage: dict, training: dict, seeds: int) -> dict:
    from ntuhr_faces import evaluation
    from ntuhr_faces.classifiers import FaceDetector, StageConfig
    from ntuhr_faces.detector_training import DetectorTraining

    cfg = StageConfig(**{**FaceDetector().config.to_dict(), **stage, "size": FaceDetector().config.size})
    runs = []
    for seed in range(seeds):
        t0 = time.perf_counter()
        r = evaluation.face_nonface_by_person(root, np.random.default_rng(seed), detector_config=cfg,
                                              training=DetectorTraining(**training))
        cv = r["cross_validated"]
        runs.append({"seed": seed, "seconds": round(time.perf_counter() - t0, 1),
                     "cv_true_positive_rate": cv["cv_true_positive_rate"],
                     "cv_false_positive_rate": cv["cv_false_positive_rate"],
                     "cv_partial_auc": cv["cv_partial_auc"], "threshold": cv["threshold"],
                     "test_true_positive_rate": cv["true_positive_rate"],
                     "test_false_positive_rate": cv["false_positive_rate"],
                     "test_oracle_true_positive_rate": r["oracle_true_positive_rate_at_fpr"],
                     "n_test_faces": r["n_test_faces"], "n_test_nonfaces": r["n_test_nonfaces"]})
        print(json.dumps(runs[-1]), file=sys.stderr, flush=True)

    def mean(key):
        return float(np.mean([r[key] for r in runs]))

    return {"stage": stage, "training": training, "per_seed": runs,
            "cv_true_positive_rate_mean": mean("cv_true_positive_rate"),
            "cv_partial_auc_mean": mean("cv_partial_auc"),
            "test_true_positive_rate_mean": mean("test_true_positive_rate"),
            "test_true_positive_rate_min": float(min(r["test_true_positive_rate"] for r in runs)),
            "test_false_positive_rate_max": float(max(r["test_false_positive_rate"] for r in runs))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--only", nargs="*", default=None, help="candidate names (default: all)")
    args = ap.parse_args(argv)
    from ntuhr_bringup.datapath import data_dir

    root = data_dir() / "faces"
    if not root.is_dir():
        print(json.dumps({"error": f"no face data at {root}: set NTUHR_DATA"}))
        return 2
    names = args.only or list(CANDIDATES)
    bad = [n for n in names if n not in CANDIDATES]
    if bad or args.seeds < 1:
        print(f"unknown candidate {bad} (known: {list(CANDIDATES)}) or --seeds < 1", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    res: dict = {"protocol": "Caltech Faces_easy split by person, 5 of 17 held out; choice by 3-fold "
                             "person cross-validation on the 12 training people",
                 "criterion": "mean cv_true_positive_rate at the pooled-CV 1 % FPR threshold, then mean cv_partial_auc",
                 "seeds": args.seeds, "candidates": {}}
    for name in names:
        stage, training = CANDIDATES[name]
        res["candidates"][name] = run_candidate(root, stage, training, args.seeds)
    ranked = sorted(names, key=lambda n: (res["candidates"][n]["cv_true_positive_rate_mean"],
                                          res["candidates"][n]["cv_partial_auc_mean"]), reverse=True)
    res["ranking_by_cv"] = ranked
    res["chosen"] = ranked[0]
    res["seconds"] = round(time.perf_counter() - t0, 1)
    emit(res, name="faces_nonface")
    return 0


if __name__ == "__main__":
    sys.exit(main())
