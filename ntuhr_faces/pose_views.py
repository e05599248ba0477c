"""Head pose from a folder layout with any number of views (report 4.4 trains 21 views).

The layout is ``DIR/<view>/<image>``: one folder per view, its name the view's label, any
number of views and images (subfolders of a view folder, e.g. one per person, are read too).
The report's NTUHR set had 21 views; the CMU data shared here has 4 (straight, left, right,
up), so the default model has 4 views. A user with a 21-view set gets a 21-view
:class:`~ntuhr_faces.classifiers.PoseClassifier` from :func:`train_pose_views`.

:func:`cross_validate_pose_views` measures it: images of each view dealt round-robin (in name
order) into ``folds`` folds, each fold tested by a classifier trained on the others.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ntuhr_faces import datasets
from ntuhr_faces.classifiers import PoseClassifier, StageConfig
from ntuhr_faces.errors import NoTrainingData, TrainingError


def load_pose_views(root: Path) -> tuple[tuple[str, ...], list[tuple[str, np.ndarray]]]:
    """The views (folder names, natural order) and [(view, grey image)] under ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise NoTrainingData(f"pose views folder {root} does not exist")
    views, items = [], []
    for d in sorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: datasets.natural_key(p.name)):
        files = sorted(
            (f for f in d.rglob("*") if f.is_file() and f.suffix.lower() in datasets.IMAGE_SUFFIXES),
            key=lambda f: datasets.natural_key(str(f.relative_to(d))),
        )
        if files:
            views.append(d.name)
            items += [(d.name, datasets.read_gray(f)) for f in files]
    if len(views) < 2:
        raise NoTrainingData(f"{root} needs at least two <view>/<image> folders, found {views}")
    return tuple(views), items


def train_pose_views(
    root: Path, rng: np.random.Generator, config: StageConfig | None = None,
    mirror: dict[str, str] | None = None,
) -> PoseClassifier:
    """A pose classifier over every view folder of ``root`` (``mirror``: view -> view of its
    mirror image, e.g. {"left30": "right30"}; None adds no mirrored copies)."""
    views, items = load_pose_views(root)
    return PoseClassifier(views, config, mirror).fit([g for _, g in items], [v for v, _ in items], rng)


def cross_validate_pose_views(
    root: Path, rng: np.random.Generator, folds: int = 3, config: StageConfig | None = None,
) -> dict:
    """Accuracy of :func:`train_pose_views`'s classifier over ``folds`` folds (see module)."""
    if folds < 2:
        raise ValueError(f"folds {folds} must be >= 2")
    views, items = load_pose_views(root)
    fold_of = np.zeros(len(items), int)
    for v in views:
        idx = [k for k, (w, _) in enumerate(items) if w == v]
        if len(idx) < folds:
            raise TrainingError(f"view {v!r} has {len(idx)} images, fewer than {folds} folds")
        fold_of[idx] = np.arange(len(idx)) % folds
    accs = []
    for f in range(folds):
        tr = [items[k] for k in range(len(items)) if fold_of[k] != f]
        te = [items[k] for k in range(len(items)) if fold_of[k] == f]
        pc = PoseClassifier(views, config).fit([g for _, g in tr], [v for v, _ in tr], rng)
        pred = pc.predict([g for _, g in te])
        accs.append(float(np.mean([p == v for (v, _), p in zip(te, pred, strict=True)])))
    return {"views": list(views), "n_views": len(views), "n_images": len(items),
            "fold_accuracy": accs, "accuracy": float(np.mean(accs)), "folds": folds}
