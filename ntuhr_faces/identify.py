"""Closed-set identity from a gallery: PCA + multi-class SVM, chosen by cross-validation.

The report's identity stage (eigenfaces + SVM) as a closed-set classifier whose SVM kernel
and C are chosen by cross-validation on the gallery alone:

1. every gallery crop is augmented (:func:`~ntuhr_faces.classifiers.augment`: the crop, its
   mirror image and both shifted by +-4 %, 10 crops);
2. features are grey pixels at 23x28 (:func:`~ntuhr_faces.classifiers.features`), projected
   onto a PCA basis of the (augmented) gallery;
3. one multi-class SVM (one-vs-one, scikit-learn ``SVC``) over the people.

The (kernel, C) pair is the one with the highest mean accuracy over ``folds`` folds of the
gallery: fold k holds out the k-th photo of every person, with all its augmented copies (so
no copy of a held-out photo is trained on); PCA and SVM are refitted inside each fold. Test
images are never seen by the choice.

Unlike :class:`~ntuhr_faces.classifiers.IdentityBank` (the node's stage) there is no
"unknown" answer and no pose routing: this measures identification among enrolled people.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ntuhr_faces.classifiers import StageConfig, augment, features
from ntuhr_faces.errors import NotTrained, TrainingError

# (kernel, C) candidates: linear on the raw PCA coefficients, RBF on whitened ones
DEFAULT_GRID: tuple[tuple[str, float], ...] = (
    ("linear", 0.001), ("linear", 0.1), ("linear", 10.0),
    ("rbf", 1.0), ("rbf", 10.0), ("rbf", 100.0),
)


@dataclass(frozen=True)
class IdentifierConfig:
    """stage : the crop's features (grey pixels, size, equalisation).
    n_components : PCA dimensions (capped by the number of training crops).
    grid : the (kernel, C) pairs cross-validated; kernel "linear" or "rbf".
    folds : cross-validation folds over each person's photos (at most the fewest photos).
    """

    stage: StageConfig = StageConfig(features="pixels", size=(23, 28), equalize=False)
    n_components: int = 100
    grid: tuple[tuple[str, float], ...] = DEFAULT_GRID
    folds: int = 5

    def __post_init__(self) -> None:
        if self.n_components < 1:
            raise ValueError(f"n_components {self.n_components} must be positive")
        if not self.grid:
            raise ValueError("grid must name at least one (kernel, C) pair")
        for kernel, c in self.grid:
            if kernel not in ("linear", "rbf") or not c > 0:
                raise ValueError(f"grid entry ({kernel!r}, {c!r}): kernel 'linear' or 'rbf' and C > 0")
        if self.folds < 2:
            raise ValueError(f"folds {self.folds} must be >= 2")


def _one_blas_thread():
    """A context with BLAS on one thread. The fits here multiply matrices of a few hundred
    to a few thousand rows by 644 columns: a second BLAS thread gains little, and on a
    machine whose cores are busy OpenBLAS's spinning threads made one 80 x 644 SVD take
    3.4 s instead of 0.07 s (measured on the 2-core build machine under load)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(1, user_api="blas")


def _space(X: np.ndarray, n_components: int, seed: int):
    """PCA basis of ``X`` (one per fold: the grid's SVMs share it)."""
    from sklearn.decomposition import PCA

    n = int(min(n_components, X.shape[0] - 1, X.shape[1]))
    # the covariance route pays a (D, D) eigendecomposition: worth it only for more samples
    # than dimensions (a 40-person gallery), not for a few people
    solver = "covariance_eigh" if X.shape[0] >= X.shape[1] else "full"
    return PCA(n, svd_solver=solver, random_state=seed).fit(X)


def _project(pca, X: np.ndarray, kernel: str) -> np.ndarray:
    """PCA coefficients; whitened (unit variance) for the RBF kernel."""
    Z = pca.transform(X)
    return Z / np.sqrt(pca.explained_variance_) if kernel == "rbf" else Z


def _svm(Z: np.ndarray, y: np.ndarray, kernel: str, c: float):
    from sklearn.svm import SVC

    return SVC(kernel=kernel, C=c, gamma="scale").fit(Z, y)


class GalleryIdentifier:
    """Closed-set identification: :meth:`fit` on a gallery {name: crops}, then :meth:`predict`."""

    def __init__(self, config: IdentifierConfig | None = None):
        self.config = config or IdentifierConfig()
        self.chosen: tuple[str, float] | None = None
        self.cv_accuracy: dict[str, float] = {}
        self._pca = None
        self._svm = None

    def _augmented(self, gallery: Mapping[str, Sequence[np.ndarray]]):
        """Features, labels, photo index (within its person) and is-the-photo-itself (not an
        augmented copy) of the augmented gallery."""
        crops, names, index, original = [], [], [], []
        for name, cs in gallery.items():
            for k, c in enumerate(cs):
                a = augment(c)
                crops += a
                names += [name] * len(a)
                index += [k] * len(a)
                original += [True] + [False] * (len(a) - 1)
        return features(crops, self.config.stage), np.array(names), np.array(index), np.array(original)

    def fit(self, gallery: Mapping[str, Sequence[np.ndarray]], rng: np.random.Generator) -> GalleryIdentifier:
        """Choose (kernel, C) by cross-validation over the gallery's photos, then fit on all."""
        with _one_blas_thread():
            return self._fit(gallery, rng)

    def _fit(self, gallery: Mapping[str, Sequence[np.ndarray]], rng: np.random.Generator) -> GalleryIdentifier:
        if len(gallery) < 2:
            raise TrainingError(f"a closed-set identifier needs at least 2 people, got {len(gallery)}")
        fewest = min(len(cs) for cs in gallery.values())
        if fewest < 2:
            raise TrainingError("every person needs at least 2 photos (one is held out in cross-validation)")
        seed = int(rng.integers(2**31))
        X, y, index, original = self._augmented(gallery)
        # photos of each person in a random order, dealt round-robin into the folds
        fold_of = np.empty(len(y), int)
        folds = min(self.config.folds, fewest)
        for name, cs in gallery.items():
            order = rng.permutation(len(cs))
            where = y == name
            fold_of[where] = np.argsort(order)[index[where]] % folds
        accs: dict[tuple[str, float], list[float]] = {kc: [] for kc in self.config.grid}
        for f in range(folds):
            tr, te = fold_of != f, (fold_of == f) & original
            pca = _space(X[tr], self.config.n_components, seed)
            for kernel, c in self.config.grid:
                svm = _svm(_project(pca, X[tr], kernel), y[tr], kernel, c)
                accs[(kernel, c)].append(float(np.mean(svm.predict(_project(pca, X[te], kernel)) == y[te])))
        scores = {kc: float(np.mean(a)) for kc, a in accs.items()}
        # the best mean; ties go to the earlier (simpler) grid entry
        self.chosen = max(self.config.grid, key=lambda kc: scores[kc])
        self.cv_accuracy = {f"{k} C={c:g}": s for (k, c), s in scores.items()}
        self._fit_chosen(X, y, seed)
        return self

    def _fit_chosen(self, X: np.ndarray, y: np.ndarray, seed: int) -> None:
        self._pca = _space(X, self.config.n_components, seed)
        self._svm = _svm(_project(self._pca, X, self.chosen[0]), y, *self.chosen)

    def refit(self, gallery: Mapping[str, Sequence[np.ndarray]], rng: np.random.Generator) -> GalleryIdentifier:
        """Refit on a changed gallery with the (kernel, C) already chosen, without
        cross-validation (a live enrolment: seconds, not tens of seconds); a first fit
        cross-validates (:meth:`fit`)."""
        if self.chosen is None:
            return self.fit(gallery, rng)
        if len(gallery) < 2:
            raise TrainingError(f"a closed-set identifier needs at least 2 people, got {len(gallery)}")
        if any(len(cs) == 0 for cs in gallery.values()):
            raise TrainingError("every person needs at least one photo")
        X, y, _, _ = self._augmented(gallery)
        with _one_blas_thread():
            self._fit_chosen(X, y, int(rng.integers(2**31)))
        return self

    @property
    def names(self) -> list[str]:
        """The people the identifier was fitted on."""
        return [] if self._svm is None else [str(n) for n in self._svm.classes_]

    def predict(self, crops: Sequence[np.ndarray]) -> list[str]:
        if self._svm is None:
            raise NotTrained("the identifier is not fitted")
        if len(crops) == 0:
            return []
        Z = _project(self._pca, features(list(crops), self.config.stage), self.chosen[0])
        return [str(n) for n in self._svm.predict(Z)]
