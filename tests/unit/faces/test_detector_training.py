"""The face / non-face training recipe: augmented positives and mined hard negatives
(generated faces and textures, no real data)."""

import numpy as np
import pytest

from ntuhr_faces.classifiers import StageConfig
from ntuhr_faces.detector_training import (
    DetectorTraining,
    augmented_positives,
    face_backgrounds,
    face_photo_crops,
    train_face_detector,
)
from ntuhr_faces.synthetic import nonface_crop, synthetic_face

pytestmark = pytest.mark.unit


def test_positives_are_the_crops_their_mirrors_and_sub_crops():
    rng = np.random.default_rng(0)
    faces = [synthetic_face(k, rng) for k in range(5)]
    out = augmented_positives(faces, np.random.default_rng(1), DetectorTraining(scale_jitter=2, min_scale=0.7))
    assert len(out) == 5 * 2 * (1 + 2)
    for k, f in enumerate(faces):
        assert np.array_equal(out[k], f) and np.array_equal(out[5 + k], f[:, ::-1])
    h, w = faces[0].shape
    for j in out[10:]:  # sub-crops: sides within [0.7, 1] of the face's
        assert 0.7 * h - 1 <= j.shape[0] <= h and 0.7 * w - 1 <= j.shape[1] <= w
    plain = augmented_positives(faces, rng, DetectorTraining(mirror=False, scale_jitter=0))
    assert len(plain) == 5


def test_face_photo_crops_are_the_face_box_and_shifted_copies_inside_the_photo():
    from ntuhr_faces import datasets

    rng = np.random.default_rng(0)
    photos = [rng.integers(0, 255, (h, w), dtype=np.uint8) for h, w in ((120, 90), (97, 133))]
    none = face_photo_crops(photos, np.random.default_rng(1), DetectorTraining())
    assert [c.shape for c in none] == [datasets.caltech_face_crop(p).shape for p in photos]
    assert all(np.array_equal(c, datasets.caltech_face_crop(p)) for c, p in zip(none, photos, strict=True))
    recipe = DetectorTraining(box_jitter=3, box_shift=0.2)
    out = face_photo_crops(photos, np.random.default_rng(1), recipe)
    assert len(out) == 2 * (1 + 3)
    for k, p in enumerate(photos):
        box = datasets.caltech_face_crop(p)
        crops = out[4 * k : 4 * k + 4]
        assert np.array_equal(crops[0], box)
        for c in crops[1:]:  # same size as the face box, found in the photo within the shift
            assert c.shape == box.shape
            hits = [(y, x) for y in range(p.shape[0] - c.shape[0] + 1) for x in range(p.shape[1] - c.shape[1] + 1)
                    if np.array_equal(p[y : y + c.shape[0], x : x + c.shape[1]], c)]
            h, w = p.shape
            x0, y0 = int(datasets.CALTECH_FACE_BOX[0] * w), int(datasets.CALTECH_FACE_BOX[1] * h)
            assert any(abs(x - x0) <= 0.2 * c.shape[1] + 1 and abs(y - y0) <= 0.2 * c.shape[0] + 1 for y, x in hits)
        assert any(not np.array_equal(c, box) for c in crops[1:])


def test_mining_adds_the_highest_scoring_negatives_and_the_detector_still_separates():
    rng = np.random.default_rng(2)
    faces = [synthetic_face(int(rng.integers(0, 30)), rng) for _ in range(40)]
    photos = [nonface_crop(rng, (120, 100)) for _ in range(12)]
    backgrounds = face_backgrounds([nonface_crop(rng, (90, 120)) for _ in range(8)], every=2)
    assert len(backgrounds) == 4 and backgrounds[0].shape == (40, 90)
    # hard_margin far below every score: each round adds exactly hard_max mined crops
    recipe = DetectorTraining(crops_per_negative=4, crops_per_background=1, hard_rounds=2, pool_per_image=5,
                              hard_max=10, hard_margin=-1e9)
    det = train_face_detector(faces, photos, backgrounds, np.random.default_rng(3), recipe)
    assert det.n_train == {"faces": 40 * 2 * 2, "nonfaces": 4 * 12 + 1 * 4 + 2 * 10}
    none = DetectorTraining(crops_per_negative=4, crops_per_background=1, hard_rounds=0)
    assert train_face_detector(faces, photos, backgrounds, np.random.default_rng(3), none).n_train["nonfaces"] == 52
    unseen = [synthetic_face(int(rng.integers(30, 60)), rng) for _ in range(20)]
    textures = [nonface_crop(rng) for _ in range(20)]
    assert det.is_face(unseen).mean() >= 0.9 and det.is_face(textures).mean() <= 0.1


def test_the_stage_is_passed_through():
    rng = np.random.default_rng(4)
    faces = [synthetic_face(k, rng) for k in range(6)]
    photos = [nonface_crop(rng, (80, 80)) for _ in range(4)]
    cfg = StageConfig(features="pixels", size=(24, 24), n_components=10, mask="ellipse")
    det = train_face_detector(faces, photos, [], rng, DetectorTraining(hard_rounds=0), cfg)
    assert det.config == cfg


def test_bad_recipes_and_inputs_are_refused():
    with pytest.raises(ValueError, match="min_scale 0.1"):
        DetectorTraining(min_scale=0.1)
    with pytest.raises(ValueError, match="hard_rounds -1"):
        DetectorTraining(hard_rounds=-1)
    with pytest.raises(ValueError, match="crops_per_negative 0"):
        DetectorTraining(crops_per_negative=0)
    with pytest.raises(ValueError, match="box_shift 0.6"):
        DetectorTraining(box_shift=0.6)
    with pytest.raises(ValueError, match="box_jitter -1"):
        DetectorTraining(box_jitter=-1)
    with pytest.raises(ValueError, match="hard_max 0"):
        DetectorTraining(hard_max=0)
    with pytest.raises(ValueError, match="no non-face photos"):
        train_face_detector([synthetic_face(0, np.random.default_rng(0))] * 2, [], [], np.random.default_rng(0))
