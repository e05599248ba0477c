#!/usr/bin/env python
"""Choose the adaptive tracker's parameters by a declared procedure, with held-out figures.

A grid over the ``AppearanceConfig`` parameters that shape the tracker (template width, the
size pull, the model update rates, the colour quantisation) is scored on every shared
sequence (Girl 1-250, David, KiteSurf) with the OTB one-pass protocol (first box given, never
re-initialised). A point is chosen on a set of sequences by the mean success AUC over them
(ties: the mean success rate, then the earlier grid point).

``--protocol loso`` (default), leave one sequence out: for each sequence the point chosen on
the *other two* is scored on it, an honest held-out figure per sequence; ``chosen`` is the
point chosen on all three (not shipped; its own figures are tuning figures). Written to
benchmarks/results/faces_tune.json.

``--protocol girl``: the point chosen on Girl 1-250 alone, scored on David and KiteSurf
(held out). Written to benchmarks/results/faces_tune_girl.json.

``--protocol halves``: the declared tuning subset is the **first half of every sequence's
frames** (Girl 1-125, David's first 235 frames, KiteSurf 1-42): each point tracks the whole
sequence one-pass, is scored on the first halves only, and the point chosen there is reported
on the second halves (frames no choice has looked at; the tracker is causal, so its boxes on
the first half do not depend on the second) and on the whole sequences. Written to
benchmarks/results/faces_tune_halves.json. **The shipped default of ``AppearanceConfig`` is
the point this protocol chooses.** A second stage, with that point fixed, chooses the face
detector's size re-estimation (``RESCALE_GRID``: how often, the score margin, the rate;
appearance.py step 4, the default model's face/non-face stage called, not trained) on the
same first halves, against the point without it; ``without_rescale`` keeps the first stage's
figures, ``rescale_points`` every second-stage point. A third stage, with the second stage's
point fixed, chooses the size anchor to the first frame's template (``ANCHOR_GRID``: the NCC
gate, the rate; appearance.py step 5) the same way, against the point without it;
``without_anchor`` keeps the second stage's figures, ``anchor_points`` every third-stage point.
``detector_on_truth``: how often step 4's detector accepts the true box itself.

The grid holds the defaults before commit ea5c67f (``OLDER_DEFAULT``, chosen by hand on all
three) and the Girl-alone choice of ea5c67f (``GIRL_ONLY_DEFAULT``), so the search cannot do
worse on all three than they did. OpenCV's ``cv2.TrackerMIL`` and CamShift (hue histogram of
the first box) are scored on the same sequences in the same run (``baselines``).

    .venv/bin/python benchmarks/faces_tune.py [--protocol loso|girl]
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit  # noqa: E402
from faces import SEQUENCES  # noqa: E402

GRID = {
    "template_px": (12, 16, 20, 24),
    "seg_rate": (0.02, 0.05, 0.1, 0.2),
    "rate": (0.02, 0.05, 0.1),  # template_rate and colour_rate together
    "bits": (3, 4, 5),
}
RESCALE_GRID = {  # halves, second stage: appearance.py step 4 with the first stage's point fixed
    "rescale_every": (3, 5, 10),
    "rescale_margin": (0.0, 0.25, 0.5, 1.0),
    "rescale_rate": (0.25, 0.5, 1.0),
}
ANCHOR_GRID = {  # halves, third stage: appearance.py step 5 with the second stage's point fixed
    "anchor_ncc": (0.6, 0.7, 0.8),
    "anchor_rate": (0.05, 0.1, 0.2, 0.3),
}
OLDER_DEFAULT = {"template_px": 16, "seg_rate": 0.05, "rate": 0.05, "bits": 4}  # before ea5c67f
GIRL_ONLY_DEFAULT = {"template_px": 12, "seg_rate": 0.1, "rate": 0.02, "bits": 4}  # ea5c67f
BASELINES = ("mil", "opencv-camshift")  # need no skin model
SKIN_BASELINES = ("report", "pipeline")  # Multi-CAMSHIFT on the skin image: PipelineConfig.report() / PipelineConfig()
CRITERION = "mean success AUC over the selection sequences; ties: mean success rate, then the earlier grid point"


def choose(points: list[dict], on: list[str]) -> int:
    """Index of the grid point chosen on the sequences ``on`` (see ``CRITERION``)."""
    def key(k: int):
        s = points[k]["scores"]
        return (np.mean([s[q]["success_auc"] for q in on]), np.mean([s[q]["success_rate"] for q in on]), -k)
    return max(range(len(points)), key=key)


def params(point: dict) -> dict:
    return {k: point[k] for k in GRID}


def summary(point: dict, on: list[str]) -> dict:
    s = point["scores"]
    return {**params(point), "mean_success_auc": float(np.mean([s[q]["success_auc"] for q in on])),
            "mean_success_rate": float(np.mean([s[q]["success_rate"] for q in on]))}


def detector_on_truth(frames, truth, detector, margin: float) -> dict:
    """How often the face detector of step 4 accepts the true box itself (grey crop of the truth
    box resampled to its input, as appearance.py crops): the share of frames scoring above its
    threshold and above threshold + ``margin``, on the first and second halves apart."""
    from ntuhr_faces.appearance import CROP_PX

    crops = []
    for f, (x, y, w, h) in zip(frames, truth, strict=True):
        fx, fy = CROP_PX / w, CROP_PX / h
        m = np.float32([[fx, 0, -x * fx], [0, fy, -y * fy]])
        crops.append(cv2.warpAffine(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), m, (CROP_PX, CROP_PX),
                                    flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))
    s = np.asarray(detector.score(crops), dtype=float) - detector.threshold
    h = len(s) // 2
    return {"above_threshold": float(np.mean(s > 0)), "above_threshold_plus_margin": float(np.mean(s > margin)),
            "first_half_above_threshold": float(np.mean(s[:h] > 0)),
            "second_half_above_threshold": float(np.mean(s[h:] > 0)),
            "median_score_minus_threshold": float(np.median(s)), "margin": margin}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--protocol", choices=("loso", "girl", "halves"), default="loso",
                    help="loso: leave one sequence out (default); girl: choose on Girl 1-250 alone; "
                         "halves: choose on the first half of every sequence")
    args = ap.parse_args(argv)

    from ntuhr_bringup.datapath import data_dir
    from ntuhr_faces import datasets
    from ntuhr_faces.appearance import AppearanceConfig
    from ntuhr_faces.face_model import FaceModel, default_model_path
    from ntuhr_faces.sequence import otb_scores, track_sequence
    from ntuhr_faces.skin import SkinModel

    root = data_dir() / "faces"
    missing = [rel for rel in SEQUENCES.values() if not (root / rel).is_dir()]
    if missing:
        print(f"no tracking sequence {missing[0]} under {root}: set NTUHR_DATA", file=sys.stderr)
        return 2
    grid = [dict(zip(GRID, v, strict=True)) for v in itertools.product(*GRID.values())]
    assert OLDER_DEFAULT in grid and GIRL_ONLY_DEFAULT in grid

    names = list(SEQUENCES)
    scored = ["Girl"] if args.protocol == "girl" else names  # the girl protocol reads nothing else
    halves = args.protocol == "halves"
    data, sizes = {}, {}
    for name in names:
        paths, truth = datasets.load_otb(root / SEQUENCES[name])
        n = min(len(paths), len(truth))
        data[name] = ([cv2.imread(str(p)) for p in paths[:n]], truth[:n])
        sizes[name] = f"{SEQUENCES[name]} frames 1-{n}"

    model_path = default_model_path()
    skin = FaceModel.load(model_path).skin if model_path.is_file() else SkinModel()
    skin_source = str(model_path) if model_path.is_file() else "generic prior (no default model cached)"

    def run(name: str, method: str, cfg: AppearanceConfig | None = None, detector=None) -> dict:
        frames, truth = data[name]
        r = track_sequence(frames, truth[0], skin if method in SKIN_BASELINES else None, method,
                           appearance=cfg, detector=detector)
        s = otb_scores(r.boxes, truth)
        out = {"success_rate": s["success_rate"], "success_auc": s["success_auc"]}
        if halves:  # the first half (tuning) and the second half (never looked at) apart
            h = len(truth) // 2
            a, b = otb_scores(r.boxes[:h], truth[:h]), otb_scores(r.boxes[h:], truth[h:])
            out["first_half"] = {"success_rate": a["success_rate"], "success_auc": a["success_auc"]}
            out["second_half"] = {"success_rate": b["success_rate"], "success_auc": b["success_auc"]}
            out["fps"] = r.fps
        return out

    def config(point: dict, **rescale) -> AppearanceConfig:
        return AppearanceConfig(template_px=point["template_px"], seg_rate=point["seg_rate"],
                                template_rate=point["rate"], colour_rate=point["rate"], bits=point["bits"],
                                **rescale)

    def score(point: dict, name: str) -> dict:
        return run(name, "adaptive", config(point))

    t0 = time.perf_counter()
    points = [{**p, "scores": {q: score(p, q) for q in scored}} for p in grid]
    res: dict = {"protocol": args.protocol, "criterion": CRITERION, "sequences": sizes,
                 "grid": {k: list(v) for k, v in GRID.items()}, "n_points": len(points)}

    if args.protocol == "loso":
        held_out = {}
        for q in names:
            on = [o for o in names if o != q]
            k = choose(points, on)
            held_out[q] = {"chosen_on": on, "point": summary(points[k], on), **points[k]["scores"][q]}
        best = choose(points, names)
        shipped = points[best]
        res["held_out"] = held_out
        res["held_out_mean"] = {m: float(np.mean([held_out[q][m] for q in names]))
                                for m in ("success_rate", "success_auc")}
        res["chosen"] = {**summary(shipped, names), "chosen_on": names, "scores": shipped["scores"],
                         "note": "chosen on all three sequences (tuning figures); not the shipped default, "
                                 "which is chosen on the first halves (faces_tune_halves.json)"}
    elif halves:
        tuning = [{**p, "scores": {q: p["scores"][q]["first_half"] for q in names}} for p in points]
        best = choose(tuning, names)
        shipped = points[best]
        res["tuning_subset"] = {q: f"frames 1-{len(data[q][1]) // 2} of {sizes[q]}" for q in names}
        res["without_rescale"] = {**params(shipped), "scores": shipped["scores"],
                                  "mean_first_half_success_auc": summary(tuning[best], names)["mean_success_auc"]}
        # second stage: the detector's size re-estimation, the first stage's point fixed; the point
        # without it (rescale_every 0) competes, so the stage cannot choose worse on the first halves
        model = FaceModel.load(model_path) if model_path.is_file() else None
        detector, provenance = (model.face, model.provenance) if model is not None else (None, {})
        if detector is None:
            print("no default face model cached: the second stage (size re-estimation) is skipped", file=sys.stderr)
        stage = [{"rescale_every": 0, "scores": shipped["scores"]}]
        for v in itertools.product(*RESCALE_GRID.values()) if detector is not None else ():
            r = dict(zip(RESCALE_GRID, v, strict=True))
            stage.append({**r, "scores": {q: run(q, "adaptive", config(shipped, **r), detector) for q in names}})
        k = choose([{"scores": {q: p["scores"][q]["first_half"] for q in names}} for p in stage], names)
        final = stage[k]
        res["rescale_grid"] = {key: list(v) for key, v in RESCALE_GRID.items()}
        res["rescale_points"] = stage[1:]
        res["rescale_detector"] = None if detector is None else {  # which face/non-face stage step 4 called
            "model": str(model_path), "sha256": hashlib.sha256(model_path.read_bytes()).hexdigest(),
            "created": provenance.get("created"), "face_trained_on": provenance.get("trained_on", {}).get("face")}
        res["chosen"] = {**params(shipped), **{key: v for key, v in final.items() if key != "scores"},
                         "chosen_on": "the first half of every sequence",
                         "mean_first_half_success_auc": float(np.mean(
                             [final["scores"][q]["first_half"]["success_auc"] for q in names])),
                         "scores": final["scores"]}
        # third stage: the size anchor to the first template, the second stage's point fixed; the
        # point without it (anchor_rate 0) competes
        fixed = {key: v for key, v in final.items() if key != "scores"}
        fixed_detector = detector if fixed["rescale_every"] > 0 else None
        anchors = [{"anchor_rate": 0.0, "scores": final["scores"]}]
        for v in itertools.product(*ANCHOR_GRID.values()):
            a = dict(zip(ANCHOR_GRID, v, strict=True))
            sc = {q: run(q, "adaptive", config(shipped, **fixed, **a), fixed_detector) for q in names}
            anchors.append({**a, "mean_first_half_success_auc": float(np.mean(
                [sc[q]["first_half"]["success_auc"] for q in names])), "scores": sc})
        k = choose([{"scores": {q: p["scores"][q]["first_half"] for q in names}} for p in anchors], names)
        res["anchor_grid"] = {key: list(v) for key, v in ANCHOR_GRID.items()}
        res["anchor_points"] = anchors[1:]
        res["anchor_best"] = max(anchors[1:], key=lambda p: p["mean_first_half_success_auc"])  # on the first halves
        res["without_anchor"] = {**res["chosen"], "scores": final["scores"]}
        final = anchors[k]
        res["chosen"] = {**res["chosen"], **{key: v for key, v in final.items() if key != "scores"},
                         "mean_first_half_success_auc": float(np.mean(
                             [final["scores"][q]["first_half"]["success_auc"] for q in names])),
                         "scores": final["scores"]}
        if detector is not None:  # step 4's evidence: does the detector accept the true face at all?
            res["detector_on_truth"] = {q: detector_on_truth(*data[q], detector, res["chosen"].get(
                "rescale_margin", 0.0)) for q in names}
        shipped = final
        res["chosen_mean"] = {part: {m: float(np.mean([shipped["scores"][q][part][m] for q in names]))
                                     for m in ("success_rate", "success_auc")} for part in ("first_half", "second_half")}
    else:
        best = choose(points, ["Girl"])
        shipped = points[best]
        held = {q: score(shipped, q) for q in names if q != "Girl"}
        res["chosen"] = {**summary(shipped, ["Girl"]), "chosen_on": ["Girl"],
                         "scores": {"Girl": shipped["scores"]["Girl"]}}
        res["held_out"] = {q: {"chosen_on": ["Girl"], "point": params(shipped), **s} for q, s in held.items()}
    for label, ref in (("older_default", OLDER_DEFAULT), ("girl_only_default", GIRL_ONLY_DEFAULT)):
        p = points[grid.index(ref)]
        res[label] = {**summary(p, scored), "scores": p["scores"]}
    res["baselines"] = {m: {q: run(q, m) for q in names} for m in (*BASELINES, *SKIN_BASELINES)}
    res["skin_model"] = skin_source  # the skin baselines' (report / pipeline) skin model
    if halves:  # the shipped point's figures beside the report's tracker, same run
        base, ours = res["baselines"], res["chosen"]["scores"]
        res["targets_missed"] = {  # by how much the shipped point misses issue 14's targets (0: met)
            q: {"success_rate": max(0.0, 0.75 - ours[q]["success_rate"]),
                "success_auc_below_best_baseline": max(
                    0.0, max(base[m][q]["success_auc"] for m in BASELINES) - ours[q]["success_auc"])}
            for q in names}
        res["report_vs_adaptive"] = {q: {m: res["chosen"]["scores"][q][m] - res["baselines"]["report"][q][m]
                                         for m in ("success_rate", "success_auc")} for q in names}
    res["points"] = points
    res["seconds"] = round(time.perf_counter() - t0, 1)
    emit(res, name={"loso": "faces_tune", "girl": "faces_tune_girl", "halves": "faces_tune_halves"}[args.protocol])
    return 0


if __name__ == "__main__":
    sys.exit(main())
