"""Evaluation protocols on the shared face data (used by the benchmark and the data tests).

Each function reads the data in place and returns a dict of figures. The baselines named
in the issue are implemented here too, so they are measured in the same run:

- identity: eigenfaces (PCA 40, no augmentation) + linear SVM on ORL images 1-5 / 6-10;
- pose: eigenfaces (raw pixels, PCA 20) + RBF SVM, no mirrors, no framing jitter;
- tracking: plain ``cv2.CamShift`` on the CbCr skin probability.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ntuhr_faces import datasets
from ntuhr_faces.classifiers import (
    UNKNOWN,
    FaceDetector,
    IdentityBank,
    PoseClassifier,
    StageConfig,
    features,
)
from ntuhr_faces.model import CMU_MIRROR, CMU_VIEWS, FaceModel, pose_training_set


def orl_split(root: Path, n_train: int = 5):
    people = datasets.load_identities(Path(root) / "orl_att")
    gallery = {n: [g for _, g in items[:n_train]] for n, items in people.items()}
    test = [(n, g) for n, items in people.items() for _, g in items[n_train:]]
    return gallery, test


def identity_fixed_split(model: FaceModel, root: Path, rng: np.random.Generator, use_pose: bool = True) -> dict:
    """ORL 1-5 enrolled / 6-10 tested with the model's identity stage (and pose routing)."""
    gallery, test = orl_split(root)
    bank = IdentityBank.from_state(model.identities.state())
    views_of = (lambda cs: model.pose.predict(cs)) if use_pose else (lambda cs: [CMU_VIEWS[0]] * len(cs))
    t0 = time.perf_counter()
    bank.enrol_many({n: (cs, views_of(cs)) for n, cs in gallery.items()}, rng)
    enrol_s = time.perf_counter() - t0
    crops = [g for _, g in test]
    t0 = time.perf_counter()
    recs = bank.recognise(crops, views_of(crops))
    ms = 1000 * (time.perf_counter() - t0) / len(crops)
    truth = [n for n, _ in test]
    return {
        "closed_set_accuracy": float(np.mean([r.best == n for r, n in zip(recs, truth, strict=True)])),
        "accuracy": float(np.mean([r.identity == n for r, n in zip(recs, truth, strict=True)])),
        "unknown_rate": float(np.mean([r.identity == UNKNOWN for r in recs])),
        "n_test": len(test),
        "ms_per_face": ms,
        "enrol_seconds": enrol_s,
    }


def identity_open_set(
    model: FaceModel,
    root: Path,
    rng: np.random.Generator,
    n_known: int = 30,
    margins: tuple[float, ...] = (0.0, 0.3, 0.6, 1.0, 1.5),
) -> dict:
    """Enrol ORL subjects 1..n_known (images 1-5); test their 6-10 and all images of the rest."""
    gallery, test = orl_split(root)
    names = list(gallery)[:n_known]
    bank = IdentityBank.from_state(model.identities.state())
    bank.enrol_many({n: (gallery[n], model.pose.predict(gallery[n])) for n in names}, rng)
    known = [(n, g) for n, g in test if n in names]
    people = datasets.load_identities(Path(root) / "orl_att")
    strangers = [g for n, items in people.items() if n not in names for _, g in items]
    rk = bank.recognise([g for _, g in known], model.pose.predict([g for _, g in known]))
    ru = bank.recognise(strangers, model.pose.predict(strangers))

    def accepted(r, margin):
        return r.best_score > bank.min_score and r.best_score - r.runner_up_score >= margin

    curve = []
    for margin in margins:
        curve.append({
            "margin": margin,
            "known_accuracy": float(np.mean([r.best == n and accepted(r, margin) for (n, _), r in zip(known, rk, strict=True)])),
            "stranger_rejection": float(np.mean([not accepted(r, margin) for r in ru])),
        })
    return {
        "known_accuracy": float(np.mean([r.identity == n for (n, _), r in zip(known, rk, strict=True)])),
        "stranger_rejection": float(np.mean([r.identity == UNKNOWN for r in ru])),
        "margin": bank.margin,
        "n_known_test": len(known),
        "n_stranger_test": len(strangers),
        "margin_curve": curve,
    }


def eigenfaces_linear_svm(root: Path, n_components: int = 40) -> float:
    """The issue's identity baseline on the same split."""
    from sklearn.decomposition import PCA
    from sklearn.svm import SVC

    gallery, test = orl_split(root)
    cfg = StageConfig(features="pixels", size=(23, 28), equalize=False)
    Xtr = features([g for cs in gallery.values() for g in cs], cfg)
    ytr = [n for n, cs in gallery.items() for _ in cs]
    Xte = features([g for _, g in test], cfg)
    pca = PCA(n_components, random_state=0).fit(Xtr)
    svm = SVC(kernel="linear", C=1.0).fit(pca.transform(Xtr), ytr)
    return float(np.mean(svm.predict(pca.transform(Xte)) == np.array([n for n, _ in test])))


def _pose_folds(users: list[str], n_folds: int) -> list[list[str]]:
    k = len(users) // n_folds
    return [users[i * k : (i + 1) * k] for i in range(n_folds)]


def pose_cross_subject(root: Path, rng: np.random.Generator, n_folds: int = 3, baseline: bool = False) -> dict:
    """Train on the other subjects, test on the held-out ones, for each of ``n_folds`` folds."""
    cmu = datasets.load_cmu_pose(Path(root) / "cmu_pose")
    users = sorted({u for u, _, _ in cmu})
    accs = []
    for held in _pose_folds(users, n_folds):
        train = [item for item in cmu if item[0] not in held]
        crops, labels = pose_training_set(train, None if baseline else 0.85)
        if baseline:
            pc = PoseClassifier(CMU_VIEWS, StageConfig(features="pixels", size=(32, 30), equalize=False, n_components=20))
        else:
            pc = PoseClassifier(CMU_VIEWS, mirror=CMU_MIRROR)
        pc.fit(crops, labels, rng)
        test = [(p, g) for u, p, g in cmu if u in held]
        pred = pc.predict([g for _, g in test])
        accs.append(float(np.mean([p == q for (p, _), q in zip(test, pred, strict=True)])))
    return {"fold_accuracy": accs, "accuracy": float(np.mean(accs)), "folds": n_folds}


def face_nonface(root: Path, rng: np.random.Generator, detector: FaceDetector | None = None) -> dict:
    """Caltech face crops 201..300 vs random crops of the second half of each non-face class.

    With ``detector`` None a detector is trained on the model's training split (Caltech faces
    1..200, CMU subjects, non-face first halves), exactly as ``train_from_data`` does.
    """
    root = Path(root)
    photos = datasets.load_caltech_faces(root / "caltech101")
    nonfaces = datasets.load_caltech_nonfaces(root / "caltech101")
    if detector is None:
        from ntuhr_faces.model import train_from_data

        detector = train_from_data(root, rng).face
    test_pos = [datasets.caltech_face_crop(p) for _, p in photos[200:300]]
    imgs = [img for items in nonfaces.values() for _, img in items[len(items) // 2 :]]
    test_neg = datasets.random_crops(imgs, 4 * len(imgs), np.random.default_rng(12345))
    pos = detector.is_face(test_pos)
    neg = detector.is_face(test_neg)
    return {
        "accuracy": float((pos.sum() + (~neg).sum()) / (len(pos) + len(neg))),
        "true_positive_rate": float(pos.mean()),
        "true_negative_rate": float(1 - neg.mean()),
        "n_faces": len(pos),
        "n_nonfaces": len(neg),
    }
