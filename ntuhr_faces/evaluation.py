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
from ntuhr_faces.detector_training import (
    DetectorTraining,
    face_backgrounds,
    face_photo_crops,
    train_face_detector,
)
from ntuhr_faces.face_model import CMU_MIRROR, CMU_VIEWS, FaceModel, pose_training_set


def orl_split(root: Path, n_train: int = 5, split_rng: np.random.Generator | None = None):
    """ORL gallery {person: crops} and test [(person, crop)]: images 1..n_train enrolled
    (the fixed split), or, with ``split_rng``, a random n_train of each person's ten."""
    people = datasets.load_identities(Path(root) / "orl_att")
    gallery, test = {}, []
    for n, items in people.items():
        order = np.arange(len(items)) if split_rng is None else split_rng.permutation(len(items))
        gallery[n] = [items[k][1] for k in order[:n_train]]
        test += [(n, items[k][1]) for k in order[n_train:]]
    return gallery, test


def identity_fixed_split(
    model: FaceModel, root: Path, rng: np.random.Generator, use_pose: bool = True,
    split_rng: np.random.Generator | None = None, bank: IdentityBank | None = None,
) -> dict:
    """ORL 1-5 enrolled / 6-10 tested with the model's identity stage (and pose routing);
    with ``split_rng`` a random 5 / 5 split of each person instead; with ``bank`` that
    (un-enrolled) identity stage instead of the model's."""
    gallery, test = orl_split(root, split_rng=split_rng)
    bank = IdentityBank.from_state((bank or model.identities).state())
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


def identity_random_splits(model: FaceModel, root: Path, n_splits: int = 10, seed: int = 0) -> dict:
    """ORL over ``n_splits`` random 5 / 5 splits (split k drawn with seed ``seed + k``) beside
    the fixed 1-5 / 6-10 one: closed-set accuracy per split, their mean and spread."""
    fixed = identity_fixed_split(model, root, np.random.default_rng(seed))
    runs = [
        identity_fixed_split(model, root, np.random.default_rng(seed + k), split_rng=np.random.default_rng(seed + k))
        for k in range(n_splits)
    ]
    acc = np.array([r["closed_set_accuracy"] for r in runs])
    rej = np.array([r["accuracy"] for r in runs])
    return {
        "fixed_split_closed_set_accuracy": fixed["closed_set_accuracy"],
        "fixed_split_accuracy_with_unknown_rejection": fixed["accuracy"],
        "random_splits_closed_set_accuracy": acc.tolist(),
        "mean": float(acc.mean()),
        "std": float(acc.std(ddof=1)) if len(acc) > 1 else 0.0,
        "min": float(acc.min()),
        "max": float(acc.max()),
        "mean_accuracy_with_unknown_rejection": float(rej.mean()),
        "n_splits": n_splits,
        "split_seeds": [seed + k for k in range(n_splits)],
    }


def report_identity_bank(root: Path, rng: np.random.Generator, n_stranger_subjects: int = 8) -> IdentityBank:
    """An identity stage of the report's kind (eigenfaces of background-masked crops), with
    the default model's strangers (the first CMU subjects), nobody enrolled."""
    from ntuhr_faces.face_model import identity_bank

    cmu = datasets.load_cmu_pose(Path(root) / "cmu_pose")
    users = sorted({u for u, _, _ in cmu})[:n_stranger_subjects]
    strangers: dict[str, list[np.ndarray]] = {}
    for u, p, g in cmu:
        if u in users:
            strangers.setdefault(p, []).append(g)
    bank = identity_bank("report")
    bank.set_strangers(strangers, rng)
    return bank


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


# Caltech-101 Faces_easy comes grouped by person: the first image of each person's run in
# image_0001..0300 (found by eye on a contact sheet of the photos; 17 people, the last run
# continues past 0300). Image numbers are 1-based.
CALTECH_PERSON_STARTS = (1, 22, 42, 69, 90, 113, 133, 159, 164, 169, 174, 194, 215, 240, 262, 267, 286)


def caltech_people(n_photos: int) -> list[list[int]]:
    """0-based photo indices of each person among the first ``n_photos`` Faces_easy images."""
    starts = [s - 1 for s in CALTECH_PERSON_STARTS if s - 1 < n_photos]
    ends = starts[1:] + [n_photos]
    return [list(range(a, b)) for a, b in zip(starts, ends, strict=True)]


def partial_auc(pos: np.ndarray, neg: np.ndarray, max_fpr: float = 0.01) -> float:
    """The mean true-positive rate over false-positive rates 0..``max_fpr``: the fraction
    of face scores above each of the ``ceil(max_fpr * len(neg))`` highest non-face scores,
    averaged (1.0: every face above them all). Finer than the rate at one threshold when
    few faces are missed, so it can tell two detectors apart by their nearest misses."""
    pos, neg = np.asarray(pos, float), np.asarray(neg, float)
    if pos.size == 0 or neg.size == 0:
        raise ValueError(f"partial AUC needs face and non-face scores, got {pos.size} and {neg.size}")
    k = max(1, int(np.ceil(max_fpr * neg.size)))
    top = np.sort(neg)[::-1][:k]
    return float(np.mean([np.mean(pos > t) for t in top]))


def face_nonface_by_person(
    root: Path, rng: np.random.Generator, test_every: int = 3, max_fpr: float = 0.01,
    pipeline_threshold: float = -0.25, detector_config: StageConfig | None = None, cv_folds: int = 3,
    training: DetectorTraining | None = None,
) -> dict:
    """Face / non-face with Caltech split by person: every ``test_every``-th person (the
    2nd, 5th, ...) is held out; a detector is trained on the other people's face crops (plus
    the model's CMU subjects and jittered copies, as ``train_from_data`` does), random crops
    of the first half of each non-face class and their own photos' backgrounds; it is tested
    on the held-out people's faces against random crops of the second half of each non-face
    class and of the held-out people's backgrounds (their offices).

    ``detector_config``: the detector's stage (default HOG + PCA + SVM; the report's
    grey-pattern eigenfaces: :func:`~ntuhr_faces.classifiers.report_face_config`).
    True-positive and false-positive rates are reported apart at the detector's threshold
    (0), at the pipeline's ``face_threshold`` (``pipeline_threshold``), both fixed before
    testing, and at the threshold chosen on the training people alone (``cross_validated``:
    ``cv_folds``-fold cross-validation by person, the lowest threshold whose pooled held-out
    FPR is <= ``max_fpr``); ``oracle_true_positive_rate_at_fpr`` is the rate at the threshold that gives a
    false-positive rate <= ``max_fpr`` on the test negatives themselves (an upper bound).
    """
    root = Path(root)
    photos = datasets.load_caltech_faces(root / "caltech101")
    people = caltech_people(len(photos))
    test_people = [p for k, p in enumerate(people) if k % test_every == test_every - 1]
    train_people = [p for k, p in enumerate(people) if k % test_every != test_every - 1]
    te = [photos[i][1] for p in test_people for i in p]
    cmu = datasets.load_cmu_pose(root / "cmu_pose")
    users = sorted({u for u, _, _ in cmu})[:8]
    cmu_faces = [g for u, _, g in cmu if u in users]
    nonfaces = datasets.load_caltech_nonfaces(root / "caltech101")
    neg_tr_imgs = [img for items in nonfaces.values() for _, img in items[: len(items) // 2]]
    neg_te_imgs = [img for items in nonfaces.values() for _, img in items[len(items) // 2 :]]

    def train(people_: list[list[int]], neg_imgs: list[np.ndarray]) -> FaceDetector:
        tr = [photos[i][1] for p in people_ for i in p]
        pos = face_photo_crops(tr, rng, training or DetectorTraining()) + cmu_faces
        return train_face_detector(pos, neg_imgs, face_backgrounds(tr), rng, training, detector_config)

    detector = train(train_people, neg_tr_imgs)
    # the threshold, from the training people alone: cross-validation by person (fold k holds
    # out every cv_folds-th training person and every cv_folds-th non-face image), the
    # held-out scores pooled, the threshold the lowest with a pooled FPR <= max_fpr
    cv_pos, cv_neg = [], []
    for k in range(cv_folds):
        held = [p for j, p in enumerate(train_people) if j % cv_folds == k]
        kept = [p for j, p in enumerate(train_people) if j % cv_folds != k]
        imgs_in = [img for j, img in enumerate(neg_tr_imgs) if j % cv_folds != k]
        imgs_out = [img for j, img in enumerate(neg_tr_imgs) if j % cv_folds == k]
        det = train(kept, imgs_in)
        held_photos = [photos[i][1] for p in held for i in p]
        cv_pos.append(det.score([datasets.caltech_face_crop(p) for p in held_photos]))
        cv_rng = np.random.default_rng(1000 + k)
        crops = datasets.random_crops(imgs_out, 4 * len(imgs_out), cv_rng)
        crops += datasets.random_crops([p[: p.shape[0] // 3] for p in held_photos], 2 * len(held_photos), cv_rng)
        cv_neg.append(det.score(crops))
    cv_pos_s, cv_neg_s = np.concatenate(cv_pos), np.concatenate(cv_neg)
    k_fp = int(np.floor(max_fpr * len(cv_neg_s)))
    thr_cv = float(np.sort(cv_neg_s)[::-1][k_fp]) if k_fp < len(cv_neg_s) else float(cv_neg_s.min())
    test_rng = np.random.default_rng(12345)
    test_neg = datasets.random_crops(neg_te_imgs, 4 * len(neg_te_imgs), test_rng)
    test_neg += datasets.random_crops([p[: p.shape[0] // 3] for p in te], 2 * len(te), test_rng)
    s_pos = detector.score([datasets.caltech_face_crop(p) for p in te])
    s_neg = detector.score(test_neg)
    at = {}
    for name, thr in (("detector", 0.0), ("pipeline", pipeline_threshold), ("cross_validated", thr_cv)):
        at[name] = {"threshold": thr, "true_positive_rate": float(np.mean(s_pos > thr)),
                    "false_positive_rate": float(np.mean(s_neg > thr))}
    # the best operating point with FPR <= max_fpr, its threshold read off the test negatives
    # themselves: an upper bound on what a threshold chosen beforehand could give
    k = int(np.floor(max_fpr * len(s_neg)))
    thr_test = float(np.sort(s_neg)[::-1][k]) if k < len(s_neg) else float(s_neg.min())
    return {
        "true_positive_rate": at["detector"]["true_positive_rate"],
        "false_positive_rate": at["detector"]["false_positive_rate"],
        "at_threshold": at,
        "cross_validated": {**at["cross_validated"], "folds": cv_folds, "cv_true_positive_rate": float(np.mean(cv_pos_s > thr_cv)),
                            "cv_false_positive_rate": float(np.mean(cv_neg_s > thr_cv)),
                            "cv_partial_auc": partial_auc(cv_pos_s, cv_neg_s, max_fpr),
                            "n_cv_faces": len(cv_pos_s), "n_cv_nonfaces": len(cv_neg_s)},
        "oracle_true_positive_rate_at_fpr": float(np.mean(s_pos > thr_test)),
        "oracle_fpr": max_fpr,
        "n_test_faces": len(s_pos),
        "n_test_nonfaces": len(s_neg),
        "test_people": [f"image_{p[0] + 1:04d}-{p[-1] + 1:04d}" for p in test_people],
        "train_people": [f"image_{p[0] + 1:04d}-{p[-1] + 1:04d}" for p in train_people],
    }


def face_nonface(root: Path, rng: np.random.Generator, detector: FaceDetector | None = None) -> dict:
    """Caltech face crops 201..300 vs random crops of the second half of each non-face class.

    With ``detector`` None a detector is trained on the model's training split (Caltech faces
    1..200, CMU subjects, non-face first halves), exactly as ``train_from_data`` does.
    """
    root = Path(root)
    photos = datasets.load_caltech_faces(root / "caltech101")
    nonfaces = datasets.load_caltech_nonfaces(root / "caltech101")
    if detector is None:
        from ntuhr_faces.face_model import train_from_data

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


def identity_cv_svm_random_splits(root: Path, n_splits: int = 10, seed: int = 0) -> dict:
    """ORL closed-set identity with :class:`~ntuhr_faces.identify.GalleryIdentifier` (PCA +
    SVM, kernel and C chosen by cross-validation on the enrolled half only) over the same
    ``n_splits`` random 5 / 5 splits as :func:`identity_random_splits` (split k drawn with
    seed ``seed + k``), beside the fixed 1-5 / 6-10 split."""
    from ntuhr_faces.identify import GalleryIdentifier

    def one(split_rng):
        gallery, test = orl_split(root, split_rng=split_rng)
        t0 = time.perf_counter()
        ident = GalleryIdentifier().fit(gallery, np.random.default_rng(seed))
        fit_s = time.perf_counter() - t0
        pred = ident.predict([g for _, g in test])
        acc = float(np.mean([p == n for p, (n, _) in zip(pred, test, strict=True)]))
        return acc, f"{ident.chosen[0]} C={ident.chosen[1]:g}", fit_s

    fixed = one(None)
    runs = [one(np.random.default_rng(seed + k)) for k in range(n_splits)]
    acc = np.array([r[0] for r in runs])
    return {
        "fixed_split_accuracy": fixed[0],
        "fixed_split_chosen": fixed[1],
        "random_splits_accuracy": acc.tolist(),
        "random_splits_chosen": [r[1] for r in runs],
        "mean": float(acc.mean()),
        "std": float(acc.std(ddof=1)) if len(acc) > 1 else 0.0,
        "min": float(acc.min()),
        "max": float(acc.max()),
        "fit_seconds_median": float(np.median([r[2] for r in runs])),
        "n_splits": n_splits,
        "split_seeds": [seed + k for k in range(n_splits)],
    }
