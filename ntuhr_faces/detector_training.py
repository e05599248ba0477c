"""Training the face / non-face stage: augmented positives and mined hard negatives.

One recipe, used by the default model (:func:`~ntuhr_faces.face_model.train_from_data`) and
by the person-split evaluation (:func:`~ntuhr_faces.evaluation.face_nonface_by_person`), so
the figure measures the detector the node runs:

1. positives: every face crop (from a face photo: its face box and ``box_jitter`` copies
   of that box shifted by up to ``box_shift`` of its sides, :func:`face_photo_crops`; a
   tracker window or a face-mask box is seldom centred on the face), its mirror image (a
   face's mirror is a face), and ``scale_jitter`` random sub-crops of each at
   [``min_scale``, 1] of its sides (how tightly the face-mask rule frames a head varies);
2. negatives: random crops of the non-face photos and of the face photos' backgrounds
   (the offices above the heads);
3. hard-negative mining (``hard_rounds`` times): a fresh pool of ``pool_per_image`` random
   crops per negative photo is scored, the ``hard_max`` highest-scoring ones (those above
   ``hard_margin``) are added to the negatives, and the detector is refitted. Random crops are
   mostly easy (sky, table); the mined ones are the textured corners a face test must reject.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ntuhr_faces import datasets
from ntuhr_faces.classifiers import FaceDetector, StageConfig, _as_gray


@dataclass(frozen=True)
class DetectorTraining:
    """How the face / non-face training set is built (see the module docstring).

    mirror : add each positive's mirror image.
    scale_jitter : random sub-crops per positive (and per mirror image).
    min_scale : the smallest sub-crop side, as a fraction of the crop's.
    crops_per_negative : random crops per non-face photo.
    crops_per_background : random crops per face-photo background.
    hard_rounds : rounds of hard-negative mining (0 = none).
    pool_per_image : candidate crops scored per negative photo in a mining round.
    hard_max : most mined negatives added per round.
    hard_margin : a candidate is hard when its decision value exceeds this.
    box_jitter : shifted face boxes per face photo (:func:`face_photo_crops`).
    box_shift : the largest shift of a face box, as a fraction of its width and height.
    """

    mirror: bool = True
    scale_jitter: int = 1
    min_scale: float = 0.7
    crops_per_negative: int = 8
    crops_per_background: int = 2
    hard_rounds: int = 1
    pool_per_image: int = 24
    hard_max: int = 600
    hard_margin: float = -1.0
    box_jitter: int = 0
    box_shift: float = 0.15

    def __post_init__(self) -> None:
        if self.box_jitter < 0 or not (0.0 <= self.box_shift <= 0.5):
            raise ValueError(f"box_jitter {self.box_jitter} must be >= 0 and box_shift {self.box_shift} within 0..0.5")
        if self.scale_jitter < 0 or self.hard_rounds < 0:
            raise ValueError(f"scale_jitter {self.scale_jitter} and hard_rounds {self.hard_rounds} must be >= 0")
        if not (0.2 <= self.min_scale <= 1.0):
            raise ValueError(f"min_scale {self.min_scale} must lie within 0.2..1")
        if self.crops_per_negative < 1 or self.crops_per_background < 0:
            raise ValueError(
                f"crops_per_negative {self.crops_per_negative} must be >= 1, "
                f"crops_per_background {self.crops_per_background} >= 0"
            )
        if self.pool_per_image < 1 or self.hard_max < 1:
            raise ValueError(f"pool_per_image {self.pool_per_image} and hard_max {self.hard_max} must be >= 1")

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def face_backgrounds(photos: Sequence[np.ndarray], every: int = 4) -> list[np.ndarray]:
    """The top third of every ``every``-th face photo: the office above the head (Caltech
    frames the face in the middle of the photo)."""
    return [p[: p.shape[0] // 3] for p in list(photos)[::every]]


def face_photo_crops(
    photos: Sequence[np.ndarray], rng: np.random.Generator, training: DetectorTraining
) -> list[np.ndarray]:
    """The face crop of each Caltech face photo (``datasets.CALTECH_FACE_BOX``) and
    ``training.box_jitter`` crops of that box shifted by uniform random offsets of up to
    ``training.box_shift`` of its width and height (kept inside the photo)."""
    out = []
    x0f, y0f = datasets.CALTECH_FACE_BOX[:2]
    for p in photos:
        box = datasets.caltech_face_crop(p)
        out.append(box)
        h, w = p.shape[:2]
        bh, bw = box.shape[:2]
        for _ in range(training.box_jitter):
            dx, dy = rng.uniform(-training.box_shift, training.box_shift, 2)
            x = int(np.clip(x0f * w + dx * bw, 0, w - bw))
            y = int(np.clip(y0f * h + dy * bh, 0, h - bh))
            out.append(p[y : y + bh, x : x + bw])
    return out


def augmented_positives(
    faces: Sequence[np.ndarray], rng: np.random.Generator, training: DetectorTraining
) -> list[np.ndarray]:
    """The face crops, their mirror images and their random sub-crops (step 1)."""
    base = [_as_gray(f) for f in faces]
    if training.mirror:
        base += [np.ascontiguousarray(g[:, ::-1]) for g in base]
    out = list(base)
    if training.scale_jitter:
        out += [j for g in base for j in datasets.jitter(g, rng, training.scale_jitter, training.min_scale)]
    return out


def train_face_detector(
    faces: Sequence[np.ndarray],
    negative_images: Sequence[np.ndarray],
    backgrounds: Sequence[np.ndarray],
    rng: np.random.Generator,
    training: DetectorTraining | None = None,
    config: StageConfig | None = None,
) -> FaceDetector:
    """A face / non-face detector from face crops, non-face photos and face-photo backgrounds.

    Parameters
    ----------
    faces : grey (or BGR) uint8 face crops.
    negative_images : photos with no face in them (crops are drawn from them).
    backgrounds : the parts of face photos with no face (may be empty).
    training : the recipe (default :class:`DetectorTraining`).
    config : the detector's stage (default: :class:`FaceDetector`'s HOG stage).
    """
    training = training or DetectorTraining()
    if len(negative_images) == 0:
        raise ValueError("no non-face photos given")
    pos = augmented_positives(faces, rng, training)
    neg = datasets.random_crops(list(negative_images), training.crops_per_negative * len(negative_images), rng)
    if len(backgrounds) and training.crops_per_background:
        neg += datasets.random_crops(list(backgrounds), training.crops_per_background * len(backgrounds), rng)
    detector = FaceDetector(config).fit(pos, neg, rng)
    pool_images = list(negative_images) + list(backgrounds)
    for _ in range(training.hard_rounds):
        pool = datasets.random_crops(pool_images, training.pool_per_image * len(pool_images), rng)
        s = detector.score(pool)
        hard = np.argsort(-s)[: training.hard_max]
        hard = hard[s[hard] > training.hard_margin]
        if len(hard) == 0:
            break
        neg += [pool[i] for i in hard]
        detector = FaceDetector(config).fit(pos, neg, rng)
    detector.n_train = {"faces": len(pos), "nonfaces": len(neg)}
    return detector


__all__ = ["DetectorTraining", "augmented_positives", "face_backgrounds", "face_photo_crops", "train_face_detector"]
