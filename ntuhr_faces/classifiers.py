"""PCA + SVM stages: face / non-face, head-pose view, identity per view (report 4.4).

Every stage takes grey face crops of any size (the output of the face-mask rule, see
:mod:`ntuhr_faces.mask`), normalises them (resize, histogram equalisation), turns them
into a feature vector (raw pixels: eigenfaces; or HOG gradient histograms, which carry head
pose far better than pixels across people), projects onto a PCA basis and classifies with
an RBF SVM (scikit-learn).

- :class:`FaceDetector`: face vs non-face (binary SVM; the decision value is the score).
- :class:`PoseClassifier`: one of ``len(views)`` head-pose views (the report used 21; the CMU
  data gives 4). Mirror images augment the training set, with left/right swapped.
- :class:`IdentityBank`: one recogniser per view. A recogniser is a PCA face space plus one
  binary RBF SVM per enrolled person (one-vs-rest) trained against everybody else *and* a
  pool of generic faces of strangers. Once two people are enrolled, a closed-set identifier
  (:class:`~ntuhr_faces.identify.GalleryIdentifier`, kernel and C cross-validated on the
  gallery) proposes the person; the name stands when that person's own SVM score is above
  ``min_score`` and beats every other person's and the strangers' competitor by ``margin``,
  else the per-person SVMs' own answer is taken, under the same rule. A face that passes
  neither is ``"unknown"``: it is never forced onto a known name. :meth:`IdentityBank.enrol` adds one person from a
  few crops by fitting only that person's SVM in the existing face space;
  :meth:`IdentityBank.enrol_many` builds a gallery at once (face space fitted to it).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from ntuhr_faces.errors import BadImage, NotTrained, TrainingError
from ntuhr_faces.mask import normalise_crop

if TYPE_CHECKING:
    from ntuhr_faces.identify import IdentifierConfig

UNKNOWN = "unknown"
STRANGERS = "__strangers__"
#: the lighting corrections a stage may apply before equalisation (see :class:`StageConfig`)
ILLUMINATION = ("none", "plane", "clahe")


@dataclass(frozen=True)
class StageConfig:
    """Features and classifier of one PCA + SVM stage.

    features : "pixels" (eigenfaces) or "hog" (gradient-orientation histograms).
    size : (w, h) [px] the crop is resized to.
    equalize : histogram-equalise the crop first.
    hog_cell : HOG cell size [px] (blocks of 2x2 cells, 9 orientation bins).
    n_components : PCA dimensions (capped by the number of samples).
    whiten : scale the PCA coefficients to unit variance.
    C, gamma : RBF SVM parameters (gamma "scale" or a positive number).
    mask : "none", or "ellipse": the pixels outside the ellipse inscribed in the normalised
        crop are set to zero before the features are taken (the report's Fig. 16: eigenfaces
        of background-masked faces, so hair and background do not enter the face space).
    illumination : what removes uneven lighting from the resized crop before it is
        equalised (:func:`normalise_patch`): "none"; "plane", the best-fit linear intensity
        plane subtracted (Sung and Poggio 1998, the lighting correction of PCA face
        detection: a face lit from one side or against a window); "clahe",
        contrast-limited adaptive equalisation in 4x4 tiles instead of one global histogram.
    """

    features: str = "pixels"
    size: tuple[int, int] = (32, 32)
    equalize: bool = True
    hog_cell: int = 8
    n_components: int = 40
    whiten: bool = True
    C: float = 10.0
    gamma: str | float = "scale"
    mask: str = "none"
    illumination: str = "none"

    def __post_init__(self) -> None:
        if self.illumination not in ILLUMINATION:
            raise ValueError(f"illumination {self.illumination!r} must be one of {ILLUMINATION}")
        if self.mask not in ("none", "ellipse"):
            raise ValueError(f"mask {self.mask!r} must be 'none' or 'ellipse'")
        if self.features not in ("pixels", "hog"):
            raise ValueError(f"features {self.features!r} must be 'pixels' or 'hog'")
        w, h = self.size
        if not (4 <= w <= 256 and 4 <= h <= 256):
            raise ValueError(f"crop size {self.size} must lie within 4..256 px")
        if self.features == "hog" and (w % self.hog_cell or h % self.hog_cell or w < 2 * self.hog_cell):
            raise ValueError(f"HOG needs a size {self.size} that is a multiple of 2 x cell {self.hog_cell}")
        if self.n_components < 1:
            raise ValueError(f"n_components {self.n_components} must be positive")
        if not (self.C > 0):
            raise ValueError(f"C {self.C} must be positive")
        if not (self.gamma == "scale" or (isinstance(self.gamma, float | int) and self.gamma > 0)):
            raise ValueError(f"gamma {self.gamma!r} must be 'scale' or a positive number")

    def to_dict(self) -> dict:
        return {
            "features": self.features,
            "size": list(self.size),
            "equalize": self.equalize,
            "hog_cell": self.hog_cell,
            "n_components": self.n_components,
            "whiten": self.whiten,
            "C": self.C,
            "gamma": self.gamma,
            "mask": self.mask,
            "illumination": self.illumination,
        }

    @classmethod
    def from_dict(cls, d: Mapping) -> StageConfig:
        d = dict(d)
        d["size"] = tuple(d["size"])
        return cls(**d)


def check_identity_name(name: str) -> None:
    """TrainingError unless ``name`` can be enrolled (not empty, not ``unknown``, no ``;``,
    ``=`` or newline: the /faces marker text is ``identity=<name>;...``)."""
    if not name or name in (UNKNOWN, STRANGERS) or any(ch in name for ch in ";=\n"):
        raise TrainingError(f"identity name {name!r} is not allowed")


def _as_gray(crop: np.ndarray) -> np.ndarray:
    g = np.asarray(crop)
    if g.ndim == 3 and g.shape[2] == 3:
        g = cv2.cvtColor(g, cv2.COLOR_BGR2GRAY)
    if g.ndim != 2 or g.size == 0 or g.dtype != np.uint8:
        raise BadImage(f"a face crop must be a non-empty uint8 image, got {g.dtype} {g.shape}")
    return g


def features(crops: Sequence[np.ndarray], config: StageConfig) -> np.ndarray:
    """(N, D) float32 feature vectors of N grey (or BGR) uint8 crops of any size."""
    if len(crops) == 0:
        raise TrainingError("no crops given")
    w, h = config.size
    if config.features == "hog":
        cell = config.hog_cell
        hog = cv2.HOGDescriptor((w, h), (2 * cell, 2 * cell), (cell, cell), (cell, cell), 9)
    out = []
    keep = _ellipse_mask(config.size) if config.mask == "ellipse" else None
    for c in crops:
        g = normalise_patch(_as_gray(c), config)
        if keep is not None:
            g = g * keep
        if config.features == "hog":
            out.append(hog.compute(g).ravel())
        else:
            out.append(g.astype(np.float32).ravel() / 255.0)
    return np.asarray(out, dtype=np.float32)


def normalise_patch(gray: np.ndarray, config: StageConfig) -> np.ndarray:
    """(h, w) uint8: a grey crop resized to ``config.size``, its lighting corrected
    (``config.illumination``) and histogram-equalised (``config.equalize``)."""
    if config.illumination == "none":
        return normalise_crop(gray, None, config.size, config.equalize)
    g = normalise_crop(gray, None, config.size, equalize=False)
    if config.illumination == "clahe":
        return cv2.createCLAHE(clipLimit=2.0, tileGridSize=(4, 4)).apply(g)
    g = _remove_plane(g)
    return cv2.equalizeHist(g) if config.equalize else g


def _remove_plane(g: np.ndarray) -> np.ndarray:
    """``g`` minus its least-squares intensity plane a x + b y + c, the mean kept, clipped."""
    h, w = g.shape
    A = _plane_basis(h, w)
    z = g.astype(np.float64).ravel()
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    flat = z - A[:, :2] @ coef[:2]  # the slope removed; the mean stays
    return np.clip(np.rint(flat), 0, 255).astype(np.uint8).reshape(h, w)


@functools.lru_cache(maxsize=8)
def _plane_basis(h: int, w: int) -> np.ndarray:
    """(h w, 3) columns x, y (centred) and 1 of every pixel of an (h, w) patch."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.c_[(xx - xx.mean()).ravel(), (yy - yy.mean()).ravel(), np.ones(h * w)]


def _ellipse_mask(size: tuple[int, int]) -> np.ndarray:
    """(h, w) uint8 1 inside the ellipse inscribed in a (w, h) crop, 0 outside."""
    w, h = size
    m = np.zeros((h, w), np.uint8)
    cv2.ellipse(m, (((w - 1) / 2, (h - 1) / 2), (w, h), 0.0), 1, -1)
    return m


def report_face_config() -> StageConfig:
    """The report's face / non-face stage (section 4.4): eigenfaces of grey patterns
    (equalised pixels, PCA) with an SVM, on background-masked crops; the default uses HOG."""
    return StageConfig(features="pixels", size=(24, 24), equalize=True, n_components=40, mask="ellipse")


def report_identity_config() -> StageConfig:
    """The report's identity eigenfaces: the default identity stage on background-masked crops."""
    return StageConfig(features="pixels", size=(23, 28), equalize=True, n_components=50, C=10.0, mask="ellipse")


def augment(crop: np.ndarray, shift: float = 0.04, mirror: bool = True) -> list[np.ndarray]:
    """The crop, its mirror image, and both shifted by +-``shift`` of the size (10 crops)."""
    g = _as_gray(crop)
    h, w = g.shape
    base = [g, np.ascontiguousarray(g[:, ::-1])] if mirror else [g]
    out = []
    dx, dy = max(1.0, shift * w), max(1.0, shift * h)
    for b in base:
        out.append(b)
        for sx, sy in ((dx, 0.0), (-dx, 0.0), (0.0, dy), (0.0, -dy)):
            m = np.float32([[1, 0, sx], [0, 1, sy]])
            out.append(cv2.warpAffine(b, m, (w, h), borderMode=cv2.BORDER_REPLICATE))
    return out


class _PcaSvm:
    """PCA projection + RBF SVM on one stage's features."""

    def __init__(self, config: StageConfig):
        self.config = config
        self.pca = None
        self.svm = None

    @property
    def fitted(self) -> bool:
        return self.svm is not None

    def fit_space(self, X: np.ndarray, rng: np.random.Generator) -> None:
        from sklearn.decomposition import PCA

        n = int(min(self.config.n_components, X.shape[0] - 1, X.shape[1]))
        if n < 1:
            raise TrainingError(f"need at least 2 samples to fit a face space, got {X.shape[0]}")
        self.pca = PCA(n, whiten=self.config.whiten, random_state=int(rng.integers(2**31)))
        self.pca.fit(X)

    def project(self, X: np.ndarray) -> np.ndarray:
        if self.pca is None:
            raise NotTrained("the PCA face space is not fitted")
        return self.pca.transform(X).astype(np.float32)

    def make_svm(self, **kw):
        from sklearn.svm import SVC

        return SVC(kernel="rbf", C=self.config.C, gamma=self.config.gamma, **kw)


class FaceDetector:
    """Face / non-face: PCA + binary RBF SVM. ``score > threshold`` means face."""

    def __init__(self, config: StageConfig | None = None, threshold: float = 0.0):
        self.config = config or StageConfig(features="hog", size=(48, 48), n_components=60)
        self.threshold = float(threshold)
        self._m = _PcaSvm(self.config)
        self.n_train: dict[str, int] = {}

    @property
    def fitted(self) -> bool:
        return self._m.fitted

    def fit(
        self, faces: Sequence[np.ndarray], nonfaces: Sequence[np.ndarray], rng: np.random.Generator
    ) -> FaceDetector:
        if len(faces) < 2 or len(nonfaces) < 2:
            raise TrainingError(
                f"face/non-face needs >= 2 crops of each class, got {len(faces)} and {len(nonfaces)}"
            )
        X = features(list(faces) + list(nonfaces), self.config)
        y = np.r_[np.ones(len(faces)), np.zeros(len(nonfaces))]
        self._m.fit_space(X, rng)
        self._m.svm = self._m.make_svm(class_weight="balanced")
        self._m.svm.fit(self._m.project(X), y)
        self.n_train = {"faces": len(faces), "nonfaces": len(nonfaces)}
        return self

    def score(self, crops: Sequence[np.ndarray]) -> np.ndarray:
        """(N,) SVM decision values (positive: face)."""
        if not self.fitted:
            raise NotTrained("the face/non-face classifier is not trained")
        return self._m.svm.decision_function(self._m.project(features(crops, self.config)))

    def is_face(self, crops: Sequence[np.ndarray]) -> np.ndarray:
        return self.score(crops) > self.threshold


class PoseClassifier:
    """Head-pose view: PCA + multi-class RBF SVM over ``views`` labels.

    ``mirror`` maps a view to the view of its mirror image (e.g. left <-> right); mirrored
    training crops are added with that label. Views not in the map are not mirrored.
    """

    def __init__(
        self,
        views: Sequence[str] = ("straight", "left", "right", "up"),
        config: StageConfig | None = None,
        mirror: Mapping[str, str] | None = None,
    ):
        if len(views) < 1 or len(set(views)) != len(views):
            raise ValueError(f"views {list(views)} must be distinct and at least one")
        for v in views:
            if not v or any(ch in v for ch in ";=\n") or v == UNKNOWN:
                raise ValueError(f"view name {v!r} is not allowed")
        self.views = tuple(views)
        self.config = config or StageConfig(
            features="hog", size=(64, 64), equalize=False, n_components=40, C=1.0
        )
        self.mirror = dict(mirror) if mirror is not None else {}
        for a, b in self.mirror.items():
            if a not in self.views or b not in self.views:
                raise ValueError(f"mirror pair {a}->{b} names a view not in {self.views}")
        self._m = _PcaSvm(self.config)
        self.n_train: dict[str, int] = {}

    @property
    def fitted(self) -> bool:
        return self._m.fitted or len(self.views) == 1

    def fit(
        self, crops: Sequence[np.ndarray], labels: Sequence[str], rng: np.random.Generator
    ) -> PoseClassifier:
        if len(crops) != len(labels):
            raise TrainingError(f"{len(crops)} crops but {len(labels)} labels")
        bad = sorted(set(labels) - set(self.views))
        if bad:
            raise TrainingError(f"pose labels {bad} are not among the views {list(self.views)}")
        if len(self.views) == 1:
            self.n_train = {self.views[0]: len(crops)}
            return self
        cs, ls = list(crops), list(labels)
        for c, lab in zip(crops, labels, strict=True):
            if lab in self.mirror:
                cs.append(np.ascontiguousarray(_as_gray(c)[:, ::-1]))
                ls.append(self.mirror[lab])
        present = sorted(set(ls))
        if len(present) < 2:
            raise TrainingError(f"pose training needs >= 2 views, got {present}")
        X = features(cs, self.config)
        self._m.fit_space(X, rng)
        self._m.svm = self._m.make_svm()
        self._m.svm.fit(self._m.project(X), np.asarray(ls))
        self.n_train = {v: int(sum(1 for lab in ls if lab == v)) for v in self.views}
        return self

    def predict(self, crops: Sequence[np.ndarray]) -> list[str]:
        if len(self.views) == 1:
            return [self.views[0]] * len(crops)
        if not self._m.fitted:
            raise NotTrained("the pose classifier is not trained")
        return [str(v) for v in self._m.svm.predict(self._m.project(features(crops, self.config)))]


@dataclass(frozen=True)
class Recognition:
    """The identity stage's answer for one crop."""

    identity: str
    confidence: float
    best: str
    best_score: float
    runner_up_score: float


@dataclass
class _Recogniser:
    """One view's face space, gallery (projected features per name) and per-person SVMs."""

    model: _PcaSvm
    gallery: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (n, D) raw features
    svms: dict[str, object] = field(default_factory=dict)
    gamma: float | None = None  # one RBF width for all of this view's SVMs
    _packed: tuple | None = None

    def packed(self) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
        """(names, support vectors (M, D), dual coefficients (P, M), intercepts (P,)).

        All person SVMs share one kernel width, so a batch is scored with a single kernel
        matrix instead of one libsvm call per person.
        """
        if self._packed is None:
            names = sorted(self.svms)
            svs = [self.svms[n].support_vectors_ for n in names]
            sv = np.concatenate(svs) if svs else np.zeros((0, 1))
            coef = np.zeros((len(names), len(sv)))
            k = 0
            for j, n in enumerate(names):
                m = len(svs[j])
                coef[j, k : k + m] = self.svms[n].dual_coef_[0]
                k += m
            b = np.array([self.svms[n].intercept_[0] for n in names])
            self._packed = (names, sv, coef, b)
        return self._packed

    def scores(self, Z: np.ndarray) -> tuple[list[str], np.ndarray]:
        names, sv, coef, b = self.packed()
        d2 = (Z * Z).sum(1)[:, None] + (sv * sv).sum(1)[None, :] - 2.0 * Z @ sv.T
        K = np.exp(-self.gamma * np.maximum(d2, 0.0))
        return names, K @ coef.T + b


class IdentityBank:
    """One identity recogniser per head-pose view, with unknown rejection and enrolment.

    Parameters
    ----------
    views : the pose views (a crop is enrolled in, and recognised by, its view's recogniser;
        views without enrolled people fall back to the pooled recogniser of all views).
    config : features and SVM of the recognisers.
    margin : the best person's score must beat the runner-up (strangers included) by this.
    min_score : the best person's SVM decision value must exceed this.
    strangers : generic face crops of people who will never be enrolled (negatives and the
        "someone else" competitor); they are stored as features.
    identifier : the config of the closed-set stage that names the enrolled person
        (:class:`~ntuhr_faces.identify.GalleryIdentifier`: PCA + SVM over all enrolled people,
        kernel and C chosen by cross-validation on the gallery; "default": its default
        config); None: the per-person SVMs name them. With it, the per-person SVMs only decide "enrolled or not": the named
        person's score must exceed ``min_score`` and beat the strangers' competitor by
        ``margin`` (with no strangers, the runner-up person). The enrolled crops are kept
        so that a live enrolment can refit it (with the kernel and C already chosen).
    """

    POOLED = "__pooled__"

    def __init__(
        self,
        views: Sequence[str],
        config: StageConfig | None = None,
        margin: float = 0.3,
        min_score: float = -0.5,
        augment_enrolment: bool = True,
        max_negatives: int = 600,
        identifier: IdentifierConfig | None | str = "default",
    ):
        self.views = tuple(views)
        self.config = config or StageConfig(
            features="pixels", size=(23, 28), equalize=True, n_components=50, C=10.0
        )
        if not (margin >= 0):
            raise ValueError(f"margin {margin} must be >= 0")
        self.margin = float(margin)
        self.min_score = float(min_score)
        self.augment_enrolment = augment_enrolment
        if max_negatives < 1:
            raise ValueError(f"max_negatives {max_negatives} must be positive")
        self.max_negatives = int(max_negatives)
        self._rec: dict[str, _Recogniser] = {}
        self._strangers: dict[str, np.ndarray] = {}  # view -> (n, D) features
        if isinstance(identifier, str):
            if identifier != "default":
                raise ValueError(f"identifier {identifier!r} must be an IdentifierConfig, None or 'default'")
            from ntuhr_faces.identify import IdentifierConfig

            identifier = IdentifierConfig()
        self.identifier_config = identifier
        self.identifier = None  # GalleryIdentifier, fitted once >= 2 people are enrolled
        self._crops: dict[str, list[np.ndarray]] = {}  # name -> enrolled grey crops

    # -- building ---------------------------------------------------------------------
    def set_strangers(
        self, crops_by_view: Mapping[str, Sequence[np.ndarray]], rng: np.random.Generator
    ) -> None:
        """Store generic faces per view and fit each view's face space on them."""
        for view, crops in crops_by_view.items():
            if view not in self.views:
                raise TrainingError(f"stranger view {view!r} is not among {list(self.views)}")
            if len(crops) < 2:
                continue
            self._strangers[view] = features(list(crops), self.config)
        pooled = [f for f in self._strangers.values()]
        if pooled:
            self._strangers[self.POOLED] = np.concatenate(pooled)
        for key, X in self._strangers.items():
            rec = _Recogniser(_PcaSvm(self.config))
            rec.model.fit_space(X, rng)
            self._rec[key] = rec

    @property
    def names(self) -> list[str]:
        return sorted({n for r in self._rec.values() for n in r.gallery})

    def enrolled_views(self, name: str) -> list[str]:
        return [v for v, r in self._rec.items() if name in r.gallery and v != self.POOLED]

    def _feats(self, crops: Sequence[np.ndarray]) -> np.ndarray:
        if self.augment_enrolment:
            crops = [a for c in crops for a in augment(c)]
        return features(list(crops), self.config)

    def _check_name(self, name: str) -> None:
        check_identity_name(name)

    def _recogniser(self, view: str) -> _Recogniser:
        if view not in self._rec:
            self._rec[view] = _Recogniser(_PcaSvm(self.config))
        return self._rec[view]

    def _fit_person(self, rec: _Recogniser, name: str, key: str, rng: np.random.Generator) -> None:
        pos = rec.model.project(rec.gallery[name])
        negs = [X for n, X in rec.gallery.items() if n != name]
        if key in self._strangers:
            negs.append(self._strangers[key])
        if not negs:
            rec.svms.pop(name, None)  # nothing to tell this person from yet
            return
        neg = np.concatenate(negs)
        if len(neg) > self.max_negatives:  # a random subset keeps enrolment fast
            neg = neg[rng.choice(len(neg), self.max_negatives, replace=False)]
        neg = rec.model.project(neg)
        X = np.concatenate([pos, neg])
        y = np.r_[np.ones(len(pos)), np.zeros(len(neg))]
        if rec.gamma is None:  # sklearn's "scale" rule, fixed once per face space
            g = self.config.gamma
            rec.gamma = float(1.0 / (X.shape[1] * X.var())) if g == "scale" else float(g)
        svm = rec.model.make_svm(class_weight="balanced")
        svm.set_params(gamma=rec.gamma)
        svm.fit(X, y)
        rec.svms[name] = svm
        rec._packed = None

    def _fit_strangers(self, rec: _Recogniser, key: str, rng: np.random.Generator) -> None:
        """The "someone else" competitor: strangers vs everybody enrolled in this view."""
        people = [X for n, X in rec.gallery.items()]
        if key not in self._strangers or not people:
            rec.svms.pop(STRANGERS, None)
            return
        saved = rec.gallery
        rec.gallery = {STRANGERS: self._strangers[key], **saved}
        try:
            key_free = "__none__"  # strangers must not be their own negatives
            self._fit_person(rec, STRANGERS, key_free, rng)
        finally:
            rec.gallery = saved

    def enrol(
        self,
        name: str,
        crops: Sequence[np.ndarray],
        views: Sequence[str],
        rng: np.random.Generator,
    ) -> None:
        """Add (or extend) one person from a few crops, without refitting anything else.

        Each crop goes to its view's recogniser and to the pooled one; only this person's
        SVMs are fitted (in the existing face spaces; a view with no face space yet gets one
        from its gallery). Other people's SVMs are left as they are.
        """
        self._check_name(name)
        if len(crops) == 0 or len(crops) != len(views):
            raise TrainingError(f"enrolment of {name!r} needs crops with one view each")
        by_view: dict[str, list[np.ndarray]] = {}
        for c, v in zip(crops, views, strict=True):
            if v not in self.views:
                raise TrainingError(f"view {v!r} is not among {list(self.views)}")
            by_view.setdefault(v, []).append(c)
        by_view[self.POOLED] = list(crops)
        for key, cs in by_view.items():
            rec = self._recogniser(key)
            X = self._feats(cs)
            old = rec.gallery.get(name)
            rec.gallery[name] = X if old is None else np.concatenate([old, X])
            if rec.model.pca is None:
                pool = [*rec.gallery.values()]
                rec.model.fit_space(np.concatenate(pool), rng)
            self._fit_person(rec, name, key, rng)
            self._fit_strangers(rec, key, rng)
        self._keep_crops({name: list(crops)})
        self._fit_identifier(rng, cross_validate=False)

    def _keep_crops(self, crops_by_name: Mapping[str, Sequence[np.ndarray]]) -> None:
        if self.identifier_config is None:
            return
        for name, cs in crops_by_name.items():
            self._crops.setdefault(name, []).extend(_as_gray(c) for c in cs)

    def _fit_identifier(self, rng: np.random.Generator, cross_validate: bool) -> None:
        """(Re)fit the closed-set identifier on the kept crops: with cross-validation of its
        kernel and C (a gallery), or with those already chosen (a live enrolment)."""
        if self.identifier_config is None:
            return
        from ntuhr_faces.identify import GalleryIdentifier

        usable = len(self._crops) >= 2 and min(len(cs) for cs in self._crops.values()) >= 2
        if not usable:
            self.identifier = None  # the per-person SVMs name the people meanwhile
            return
        if cross_validate or self.identifier is None:
            self.identifier = GalleryIdentifier(self.identifier_config).fit(self._crops, rng)
        else:
            self.identifier.refit(self._crops, rng)

    def enrol_many(
        self,
        gallery: Mapping[str, tuple[Sequence[np.ndarray], Sequence[str]]],
        rng: np.random.Generator,
    ) -> None:
        """Build the gallery at once: name -> (crops, views).

        Each view's face space is refitted to its gallery plus strangers (the eigenfaces
        protocol), then every person's SVM is fitted against all others.
        """
        for name in gallery:
            self._check_name(name)
        per_view: dict[str, dict[str, list[np.ndarray]]] = {}
        for name, (crops, views) in gallery.items():
            if len(crops) == 0 or len(crops) != len(views):
                raise TrainingError(f"enrolment of {name!r} needs crops with one view each")
            for c, v in zip(crops, views, strict=True):
                if v not in self.views:
                    raise TrainingError(f"view {v!r} is not among {list(self.views)}")
                per_view.setdefault(v, {}).setdefault(name, []).append(c)
                per_view.setdefault(self.POOLED, {}).setdefault(name, []).append(c)
        for key, people in per_view.items():
            rec = self._recogniser(key)
            for name, cs in people.items():
                X = self._feats(cs)
                old = rec.gallery.get(name)
                rec.gallery[name] = X if old is None else np.concatenate([old, X])
            pool = list(rec.gallery.values())
            if key in self._strangers:
                pool.append(self._strangers[key])
            rec.model.fit_space(np.concatenate(pool), rng)
            rec.gamma, rec.svms, rec._packed = None, {}, None
            for name in rec.gallery:
                self._fit_person(rec, name, key, rng)
            self._fit_strangers(rec, key, rng)
        self._keep_crops({name: crops for name, (crops, _) in gallery.items()})
        self._fit_identifier(rng, cross_validate=True)

    def forget(self, name: str, rng: np.random.Generator | None = None) -> None:
        """Remove a person (the others' SVMs keep them as negatives until refitted; the
        closed-set identifier is refitted without them, seeded by ``rng``)."""
        if name not in self.names:
            raise KeyError(f"{name!r} is not enrolled")
        for rec in self._rec.values():
            rec.gallery.pop(name, None)
            rec.svms.pop(name, None)
            rec._packed = None
        if self._crops.pop(name, None) is not None and self.identifier is not None:
            self._fit_identifier(rng or np.random.default_rng(0), cross_validate=False)

    # -- recognising ------------------------------------------------------------------
    def recognise(self, crops: Sequence[np.ndarray], views: Sequence[str]) -> list[Recognition]:
        """Identity (or ``"unknown"``) of each crop.

        The crop's view recogniser and the pooled one both answer; the clearer answer (the
        larger gap between the best and the runner-up) wins, since a pose stage trained on
        other people can send a frontal face to a side view.
        """
        if len(crops) != len(views):
            raise ValueError(f"{len(crops)} crops but {len(views)} views")
        n = len(crops)
        if n == 0:
            return []
        if not any(r.svms for r in self._rec.values()):
            return [Recognition(UNKNOWN, 0.0, UNKNOWN, -np.inf, -np.inf) for _ in crops]
        X = features(list(crops), self.config)
        named = self._named(crops)
        # per crop: (gap, name, best, second) of each recogniser consulted, for the
        # per-person SVMs' own best and for the identifier's name
        answers: list[list[tuple[float, str, float, float]]] = [[] for _ in range(n)]
        by_name: list[list[tuple[float, str, float, float]]] = [[] for _ in range(n)]
        groups: dict[str, list[int]] = {}
        for i, v in enumerate(views):
            groups.setdefault(v, []).append(i)
        groups[self.POOLED] = list(range(n))
        for key, idx in groups.items():
            rec = self._rec.get(key)
            if rec is None or not rec.svms:
                continue
            names, S = rec.scores(rec.model.project(X[idx]))
            people = [j for j, n in enumerate(names) if n != STRANGERS]
            if not people:
                continue
            stranger = names.index(STRANGERS) if STRANGERS in names else None
            for row, i in enumerate(idx):
                s = S[row, people]
                order = np.argsort(-s)
                best = float(s[order[0]])
                # the runner-up: the next person or the strangers' competitor, whichever is
                # higher; with one person and no strangers, the SVM's negative margin
                rivals = [float(s[order[1]])] if len(order) > 1 else []
                if stranger is not None:
                    rivals.append(float(S[row, stranger]))
                second = max(rivals) if rivals else -1.0
                answers[i].append((best - second, names[people[order[0]]], best, second))
                if named is not None and named[i] in names:
                    # the identifier's person against every other person and the strangers'
                    # competitor: its name stands only when that person's own SVM agrees it is
                    # them (in the default world the identifier called one of the two people
                    # by the other's name, and the strangers' competitor alone let it through)
                    j = names.index(named[i])
                    rivals = [float(S[row, k]) for k in people if k != j]
                    if stranger is not None:
                        rivals.append(float(S[row, stranger]))
                    rival = max(rivals, default=-1.0)
                    by_name[i].append((float(S[row, j]) - rival, named[i], float(S[row, j]), rival))
        out: list[Recognition] = []
        for cands, named_cands in zip(answers, by_name, strict=True):
            if not cands:
                out.append(Recognition(UNKNOWN, 0.0, UNKNOWN, -np.inf, -np.inf))
                continue
            # the identifier's name when its person's SVM accepts it; else the per-person
            # SVMs' own answer (a gallery of a few photos framed unlike the camera's crops
            # can mislead a closed-set SVM chosen on those few photos)
            gap, name, best, second = max(named_cands) if named_cands else (-np.inf, UNKNOWN, -np.inf, -np.inf)
            if not (best > self.min_score and gap >= self.margin):
                gap, name, best, second = max(cands)
            known = best > self.min_score and gap >= self.margin
            conf = float(1.0 / (1.0 + np.exp(float(np.clip(-2.0 * (gap - self.margin), -50, 50)))))
            out.append(
                Recognition(name if known else UNKNOWN, conf if known else 1.0 - conf, name, best, second)
            )
        return out

    def _named(self, crops: Sequence[np.ndarray]) -> list[str] | None:
        """The identifier's name for each crop, or None when it does not cover everybody
        enrolled (then the per-person SVMs name the people)."""
        if self.identifier is None or set(self.identifier.names) != set(self.names):
            return None
        return self.identifier.predict(list(crops))

    # -- persistence ------------------------------------------------------------------
    def state(self) -> dict:
        return {
            "views": list(self.views),
            "config": self.config.to_dict(),
            "margin": self.margin,
            "min_score": self.min_score,
            "augment_enrolment": self.augment_enrolment,
            "max_negatives": self.max_negatives,
            "rec": {k: (r.model.pca, r.gallery, r.svms, r.gamma) for k, r in self._rec.items()},
            "strangers": self._strangers,
            "identifier_config": self.identifier_config,
            "identifier": self.identifier,
            "crops": self._crops,
        }

    @classmethod
    def from_state(cls, s: dict) -> IdentityBank:
        bank = cls(
            s["views"],
            StageConfig.from_dict(s["config"]),
            s["margin"],
            s["min_score"],
            s["augment_enrolment"],
            s.get("max_negatives", 600),
            s.get("identifier_config"),
        )
        bank.identifier = s.get("identifier")
        bank._crops = {n: list(cs) for n, cs in s.get("crops", {}).items()}
        for k, (pca, gallery, svms, gamma) in s["rec"].items():
            m = _PcaSvm(bank.config)
            m.pca = pca
            bank._rec[k] = _Recogniser(m, dict(gallery), dict(svms), gamma)
        bank._strangers = dict(s["strangers"])
        return bank



__all__ = [
    "UNKNOWN",
    "FaceDetector",
    "IdentityBank",
    "PoseClassifier",
    "Recognition",
    "StageConfig",
    "augment",
    "check_identity_name",
    "features",
]
