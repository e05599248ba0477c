"""PCA + SVM stages on generated faces (no real data)."""

import numpy as np
import pytest

from ntuhr_faces.classifiers import UNKNOWN, FaceDetector, IdentityBank, PoseClassifier, StageConfig
from ntuhr_faces.errors import NotTrained, TrainingError
from ntuhr_faces.synthetic import VIEWS, nonface_crop, synthetic_face

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(42)


def test_face_detector_separates_faces_from_textures(rng):
    faces = [synthetic_face(int(rng.integers(0, 30)), rng) for _ in range(60)]
    nonfaces = [nonface_crop(rng) for _ in range(60)]
    fd = FaceDetector().fit(faces, nonfaces, rng)
    tf = [synthetic_face(int(rng.integers(30, 60)), rng) for _ in range(30)]  # unseen people
    tn = [nonface_crop(rng) for _ in range(30)]
    acc = (fd.is_face(tf).sum() + (~fd.is_face(tn)).sum()) / 60
    assert acc >= 0.95


def test_pose_classifier_learns_views_and_uses_mirrors(rng):
    crops = [synthetic_face(k % 10, rng, view=VIEWS[k % 4]) for k in range(80)]
    labels = [VIEWS[k % 4] for k in range(80)]
    pc = PoseClassifier(VIEWS, mirror={"left": "right", "right": "left"}).fit(crops, labels, rng)
    assert pc.n_train["left"] == pc.n_train["right"] == 40  # 20 own + 20 mirrored each
    test = [(v, synthetic_face(k, rng, view=v)) for k in range(20, 30) for v in VIEWS]
    pred = pc.predict([c for _, c in test])
    assert np.mean([p == v for (v, _), p in zip(test, pred, strict=True)]) >= 0.9


def test_number_of_views_is_a_parameter(rng):
    one = PoseClassifier(("any",)).fit([synthetic_face(0, rng)], ["any"], rng)
    assert one.predict([synthetic_face(1, rng)]) == ["any"]
    two = PoseClassifier(("a", "b")).fit(
        [synthetic_face(0, rng, view="left") for _ in range(10)] + [synthetic_face(0, rng, view="right") for _ in range(10)],
        ["a"] * 10 + ["b"] * 10,
        rng,
    )
    assert set(two.predict([synthetic_face(3, rng, view="left")])) <= {"a", "b"}


def _bank(rng, people=range(6), n=4, margin=0.3):
    bank = IdentityBank(["straight"], margin=margin)
    bank.set_strangers({"straight": [synthetic_face(100 + k % 10, rng) for k in range(40)]}, rng)
    gallery = {f"p{k}": ([synthetic_face(k, rng) for _ in range(n)], ["straight"] * n) for k in people}
    bank.enrol_many(gallery, rng)
    return bank


def test_identity_recognition_on_generated_people(rng):
    bank = _bank(rng)
    test = [(f"p{k}", synthetic_face(k, rng)) for k in range(6) for _ in range(5)]
    recs = bank.recognise([c for _, c in test], ["straight"] * len(test))
    assert np.mean([r.best == n for (n, _), r in zip(test, recs, strict=True)]) >= 0.9
    assert np.mean([r.identity == n for (n, _), r in zip(test, recs, strict=True)]) >= 0.8
    for r in recs:
        assert 0.0 <= r.confidence <= 1.0
        assert r.identity in (r.best, UNKNOWN)


def test_unknown_when_the_margin_is_not_met(rng):
    bank = _bank(rng, margin=1e6)  # no answer can beat the runner-up by that much
    recs = bank.recognise([synthetic_face(0, rng)], ["straight"])
    assert recs[0].identity == UNKNOWN
    assert recs[0].best == "p0"  # the best guess is still reported, just not as the identity


def test_enrol_a_new_person_without_touching_the_others(rng):
    bank = _bank(rng, people=range(4))
    before = {n: bank._rec["straight"].svms[n] for n in ("p0", "p1")}
    pca = bank._rec["straight"].model.pca
    bank.enrol("newcomer", [synthetic_face(7, rng) for _ in range(3)], ["straight"] * 3, rng)
    assert "newcomer" in bank.names
    assert bank._rec["straight"].svms["p0"] is before["p0"]  # other people's SVMs kept
    assert bank._rec["straight"].model.pca is pca  # face space kept
    recs = bank.recognise([synthetic_face(7, rng) for _ in range(5)], ["straight"] * 5)
    assert sum(r.best == "newcomer" for r in recs) >= 4
    bank.forget("newcomer")
    assert "newcomer" not in bank.names


def test_the_closed_set_identifier_names_people_and_a_live_enrolment_refits_it(rng):
    """The node's identity stage: the CV-chosen multi-class SVM names the person, the
    per-person SVMs only accept or reject; a live enrolment refits it with the kernel and C
    chosen on the gallery (no new cross-validation); the state keeps it."""
    bank = _bank(rng, people=range(5))
    ident = bank.identifier
    assert ident is not None and sorted(ident.names) == bank.names
    chosen = ident.chosen
    crops = [synthetic_face(k, rng) for k in range(5) for _ in range(3)]
    recs = bank.recognise(crops, ["straight"] * len(crops))
    # the identifier names them, bar the crops its person's SVM rejects (the fallback below)
    assert np.mean([r.best == p for r, p in zip(recs, ident.predict(crops), strict=True)]) >= 0.8
    assert np.mean([r.best == f"p{k // 3}" for k, r in enumerate(recs)]) >= 0.8  # chance: 0.2
    bank.enrol("newcomer", [synthetic_face(7, rng) for _ in range(3)], ["straight"] * 3, rng)
    assert bank.identifier.chosen == chosen and "newcomer" in bank.identifier.names
    recs = bank.recognise([synthetic_face(7, rng) for _ in range(5)], ["straight"] * 5)
    assert sum(r.best == "newcomer" for r in recs) >= 4
    again = IdentityBank.from_state(bank.state())
    assert again.identifier.predict(crops) == bank.identifier.predict(crops)
    assert again.recognise(crops, ["straight"] * len(crops)) == bank.recognise(crops, ["straight"] * len(crops))
    bank.forget("newcomer", np.random.default_rng(0))
    assert "newcomer" not in bank.identifier.names


def test_a_name_the_persons_svm_rejects_falls_back_to_the_per_person_answer(rng, monkeypatch):
    """A closed-set SVM chosen on a few gallery photos can name the wrong person for crops
    framed unlike them; when that person's SVM rejects the crop, the per-person SVMs answer."""
    bank = _bank(rng, people=range(4))
    crops = [synthetic_face(0, rng) for _ in range(4)]
    monkeypatch.setattr(bank.identifier, "predict", lambda cs: ["p3"] * len(cs))
    recs = bank.recognise(crops, ["straight"] * 4)
    assert sum(r.best == "p0" for r in recs) >= 3


def test_without_the_identifier_the_per_person_svms_name_people(rng):
    bank = IdentityBank(["straight"], identifier=None)
    gallery = {f"p{k}": ([synthetic_face(k, rng) for _ in range(4)], ["straight"] * 4) for k in range(4)}
    bank.enrol_many(gallery, rng)
    assert bank.identifier is None
    recs = bank.recognise([synthetic_face(2, rng) for _ in range(4)], ["straight"] * 4)
    assert sum(r.best == "p2" for r in recs) >= 3
    one = IdentityBank(["straight"])  # one person: nothing to choose among, no identifier yet
    one.enrol("solo", [synthetic_face(0, rng) for _ in range(3)], ["straight"] * 3, rng)
    assert one.identifier is None
    with pytest.raises(ValueError, match="identifier 'svm'"):
        IdentityBank(["straight"], identifier="svm")


def test_bad_inputs(rng):
    with pytest.raises(NotTrained, match="not trained"):
        FaceDetector().score([synthetic_face(0, rng)])
    with pytest.raises(TrainingError, match=">= 2 crops"):
        FaceDetector().fit([synthetic_face(0, rng)], [nonface_crop(rng)], rng)
    with pytest.raises(TrainingError, match="not among the views"):
        PoseClassifier(("a", "b")).fit([synthetic_face(0, rng)], ["c"], rng)
    with pytest.raises(ValueError, match="distinct"):
        PoseClassifier(("a", "a"))
    with pytest.raises(TrainingError, match="not allowed"):
        IdentityBank(["straight"]).enrol("unknown", [synthetic_face(0, rng)], ["straight"], rng)
    with pytest.raises(TrainingError, match="one view each"):
        IdentityBank(["straight"]).enrol("x", [synthetic_face(0, rng)], [], rng)
    with pytest.raises(ValueError, match="'pixels' or 'hog'"):
        StageConfig(features="sift")
    with pytest.raises(ValueError, match="multiple"):
        StageConfig(features="hog", size=(30, 30), hog_cell=8)


def test_ellipse_mask_removes_the_background_from_the_features():
    """The report's Fig. 16: eigenfaces of background-masked crops. Two crops that differ only
    outside the inscribed ellipse give the same masked features."""
    from ntuhr_faces.classifiers import features, report_face_config, report_identity_config

    a = np.full((56, 46), 120, np.uint8)
    b = a.copy()
    b[:6, :6] = 255  # a corner: background
    b[-6:, -6:] = 0
    plain = StageConfig(features="pixels", size=(23, 28), equalize=False)
    masked = StageConfig(features="pixels", size=(23, 28), equalize=False, mask="ellipse")
    assert not np.allclose(features([a], plain), features([b], plain))
    assert np.allclose(features([a], masked), features([b], masked))
    assert report_face_config().features == "pixels" and report_face_config().mask == "ellipse"
    assert report_identity_config().mask == "ellipse"
    assert StageConfig.from_dict(masked.to_dict()) == masked
    with pytest.raises(ValueError, match="mask"):
        StageConfig(mask="box")


def test_report_grey_pattern_face_stage_separates_faces_from_textures(rng):
    from ntuhr_faces.classifiers import report_face_config

    faces = [synthetic_face(int(rng.integers(0, 30)), rng) for _ in range(60)]
    nonfaces = [nonface_crop(rng) for _ in range(60)]
    fd = FaceDetector(report_face_config()).fit(faces, nonfaces, rng)
    tf = [synthetic_face(int(rng.integers(30, 60)), rng) for _ in range(30)]
    tn = [nonface_crop(rng) for _ in range(30)]
    assert fd.is_face(tf).mean() >= 0.9 and fd.is_face(tn).mean() <= 0.1


def test_plane_illumination_removes_a_lighting_gradient():
    """A crop lit from one side (a linear ramp added) normalises like the evenly lit one once
    the best-fit plane is removed; with global equalisation alone it does not."""
    from ntuhr_faces.classifiers import normalise_patch

    face = synthetic_face(3, np.random.default_rng(0))
    h, w = face.shape
    ramp = np.linspace(-60, 60, w)[None, :] * np.ones((h, 1))
    lit = np.clip(face.astype(float) * 0.6 + 50 + ramp, 0, 255).astype(np.uint8)
    for illum in ("none", "plane"):
        cfg = StageConfig(features="pixels", size=(32, 32), illumination=illum)
        a, b = normalise_patch(face, cfg).astype(float), normalise_patch(lit, cfg).astype(float)
        err = np.mean(np.abs(a - b))
        if illum == "none":
            err_none = err
    assert err < 0.6 * err_none
    # the slope is gone: the left and right halves of a pure ramp end with equal means
    plane = StageConfig(features="pixels", size=(32, 32), equalize=False, illumination="plane")
    flat = normalise_patch(np.clip(128 + ramp, 0, 255).astype(np.uint8), plane).astype(float)
    assert abs(flat[:, :16].mean() - flat[:, 16:].mean()) < 1.0
    clahe = StageConfig(features="hog", size=(48, 48), illumination="clahe")
    out = normalise_patch(lit, clahe)
    assert out.shape == (48, 48) and out.dtype == np.uint8
    assert StageConfig.from_dict(clahe.to_dict()) == clahe
    old = {k: v for k, v in clahe.to_dict().items() if k != "illumination"}  # a config written before
    assert StageConfig.from_dict(old).illumination == "none"
    with pytest.raises(ValueError, match="illumination 'retinex'"):
        StageConfig(illumination="retinex")
