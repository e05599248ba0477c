"""Figures on the real face data (read in place from $NTUHR_DATA/faces; skipped without it).

The thresholds sit a little below what the benchmark measured (benchmarks/faces.py), so a
regression fails and ordinary seed noise does not.
"""

import cv2
import numpy as np
import pytest

from ntuhr_bringup.datapath import data_dir
from ntuhr_faces import datasets, evaluation
from ntuhr_faces.face_model import train_from_data
from ntuhr_faces.sequence import otb_scores, success_rate, track_sequence

ROOT = data_dir() / "faces"
pytestmark = [
    pytest.mark.data,
    pytest.mark.slow,
    pytest.mark.skipif(not ROOT.is_dir(), reason=f"no face data at {ROOT} (set NTUHR_DATA)"),
]


@pytest.fixture(scope="module")
def model():
    return train_from_data(ROOT, np.random.default_rng(0))


def test_orl_fixed_split_identity(model):
    r = evaluation.identity_fixed_split(model, ROOT, np.random.default_rng(0))
    assert r["n_test"] == 200
    assert r["closed_set_accuracy"] >= 0.95  # measured 0.970 (baseline eigenfaces + linear SVM 0.89)
    assert r["accuracy"] >= 0.92  # with unknown rejection at the default margin: 0.965


def test_cmu_pose_on_unseen_subjects():
    r = evaluation.pose_cross_subject(ROOT, np.random.default_rng(0))
    assert r["accuracy"] >= 0.86  # measured 0.875-0.881 over seeds (3-fold, 4 held-out subjects each)
    assert min(r["fold_accuracy"]) >= 0.78  # the hardest fold: 0.80


def test_face_nonface_on_held_out_caltech(model):
    r = evaluation.face_nonface(ROOT, np.random.default_rng(0), model.face)
    assert r["accuracy"] >= 0.98  # measured 0.995


def test_girl_sequence_beats_plain_camshift(model):
    paths, truth = datasets.load_sequence(ROOT / "girl_sequence" / "img", ROOT / "girl_sequence" / "groundtruth_rect.txt")
    frames = [cv2.imread(str(p)) for p in paths]
    ours = success_rate(track_sequence(frames, truth[0], model.skin, "multicamshift").boxes, truth)
    base = success_rate(track_sequence(frames, truth[0], model.skin, "camshift").boxes, truth)
    assert ours >= 0.9  # measured 0.932
    assert base < 0.6 < ours  # plain CamShift on CbCr skin: 0.48


def test_caltech_people_partition_the_photos_and_the_split_is_by_person():
    people = evaluation.caltech_people(300)
    assert len(people) == 17
    assert sorted(i for p in people for i in p) == list(range(300))
    r = evaluation.face_nonface_by_person(ROOT, np.random.default_rng(0))
    held = {i for name in r["test_people"] for i in range(int(name[6:10]), int(name[11:15]) + 1)}
    trained = {i for name in r["train_people"] for i in range(int(name[6:10]), int(name[11:15]) + 1)}
    assert held and not held & trained
    assert r["true_positive_rate"] >= 0.95  # measured 0.974 (target 0.98)
    assert r["false_positive_rate"] <= 0.02  # measured 0.009
    # the cross-validated threshold comes from the training people: on their pooled held-out
    # scores it keeps the FPR at or below 1 %
    cv = r["cross_validated"]
    assert cv["cv_false_positive_rate"] <= 0.01 and cv["folds"] == 3
    assert cv["n_cv_faces"] == len(trained) and np.isfinite(cv["threshold"])


def test_orl_random_splits_are_5_5_partitions():
    gallery, test = evaluation.orl_split(ROOT, split_rng=np.random.default_rng(3))
    fixed, _ = evaluation.orl_split(ROOT)
    assert all(len(v) == 5 for v in gallery.values()) and len(test) == 200
    assert any(not all(np.array_equal(a, b) for a, b in zip(gallery[n], fixed[n], strict=True)) for n in gallery)


def test_adaptive_tracker_defaults_are_the_point_chosen_on_the_first_halves():
    """The tracker's defaults are the point benchmarks/faces_tune.py --protocol halves chose on
    the first half of every shared sequence (its committed results file), the leave-one-out
    file's held-out points never saw their sequence, and on Girl 1-250 the defaults reproduce
    the halves file's scores, first and second half apart."""
    import json
    from pathlib import Path

    from ntuhr_faces.appearance import AppearanceConfig

    results = Path(__file__).parents[3] / "benchmarks" / "results"
    halves = json.loads((results / "faces_tune_halves.json").read_text())
    loso = json.loads((results / "faces_tune.json").read_text())
    d = AppearanceConfig()
    chosen = halves["chosen"]
    names = ["Girl", "David", "KiteSurf"]
    assert halves["protocol"] == "halves" and chosen["chosen_on"] == "the first half of every sequence"
    assert (d.template_px, d.seg_rate, d.template_rate, d.colour_rate, d.bits) == (
        chosen["template_px"], chosen["seg_rate"], chosen["rate"], chosen["rate"], chosen["bits"])
    # step 4 (the size re-estimated by the detector), chosen in the second stage on the same halves
    assert (d.rescale_every, d.rescale_margin, d.rescale_rate) == (
        chosen["rescale_every"], chosen["rescale_margin"], chosen["rescale_rate"])
    # step 5 (the size anchored to the first template), the third stage: off unless it chose it
    assert d.anchor_rate == chosen["anchor_rate"]
    if d.anchor_rate > 0:
        assert d.anchor_ncc == chosen["anchor_ncc"]
    assert loso["protocol"] == "loso"
    for q in names:  # each held-out figure comes from a point chosen without that sequence
        assert loso["held_out"][q]["chosen_on"] == [o for o in names if o != q]
    paths, truth = datasets.load_otb(ROOT / "girl_sequence")
    n = min(len(paths), len(truth))
    frames = [cv2.imread(str(p)) for p in paths[:n]]
    boxes = track_sequence(frames, truth[0]).boxes
    girl = chosen["scores"]["Girl"]
    assert otb_scores(boxes, truth[:n])["success_rate"] == pytest.approx(girl["success_rate"])
    h = n // 2
    assert otb_scores(boxes[:h], truth[:h])["success_rate"] == pytest.approx(girl["first_half"]["success_rate"])
    assert otb_scores(boxes[h:], truth[h:n])["success_rate"] == pytest.approx(girl["second_half"]["success_rate"])
