"""Closed-set identity with the SVM chosen by cross-validation on the gallery (generated faces)."""

import numpy as np
import pytest

from ntuhr_faces.errors import NotTrained, TrainingError
from ntuhr_faces.identify import GalleryIdentifier, IdentifierConfig
from ntuhr_faces.synthetic import synthetic_face

pytestmark = pytest.mark.unit


def _people(rng, n_people, n_photos):
    return {f"p{k}": [synthetic_face(k, rng) for _ in range(n_photos)] for k in range(n_people)}


def test_identifies_people_from_new_photos_and_says_what_it_chose():
    rng = np.random.default_rng(3)
    gallery = _people(rng, 6, 4)
    cfg = IdentifierConfig(grid=(("linear", 0.1), ("rbf", 10.0)), folds=4)
    ident = GalleryIdentifier(cfg).fit(gallery, np.random.default_rng(0))
    test = [(f"p{k}", synthetic_face(k, rng)) for k in range(6) for _ in range(3)]
    pred = ident.predict([c for _, c in test])
    assert np.mean([p == n for p, (n, _) in zip(pred, test, strict=True)]) >= 0.9
    assert ident.chosen in cfg.grid
    assert sorted(ident.cv_accuracy) == ["linear C=0.1", "rbf C=10"]
    assert all(0.0 <= a <= 1.0 for a in ident.cv_accuracy.values())


def test_the_choice_sees_the_gallery_only():
    """The same gallery gives the same choice and the same cross-validated accuracies,
    whatever is later predicted (the test images cannot enter the choice)."""
    rng = np.random.default_rng(4)
    gallery = _people(rng, 4, 3)
    cfg = IdentifierConfig(grid=(("linear", 0.001), ("linear", 10.0)), folds=3)
    a = GalleryIdentifier(cfg).fit(gallery, np.random.default_rng(1))
    b = GalleryIdentifier(cfg).fit(gallery, np.random.default_rng(1))
    assert (a.chosen, a.cv_accuracy) == (b.chosen, b.cv_accuracy)


def test_bad_galleries_and_configs_are_refused():
    rng = np.random.default_rng(5)
    with pytest.raises(TrainingError, match="at least 2 people"):
        GalleryIdentifier().fit(_people(rng, 1, 3), rng)
    with pytest.raises(TrainingError, match="at least 2 photos"):
        GalleryIdentifier().fit({"a": [synthetic_face(0, rng)], "b": [synthetic_face(1, rng)] * 2}, rng)
    with pytest.raises(NotTrained):
        GalleryIdentifier().predict([synthetic_face(0, rng)])
    with pytest.raises(ValueError, match="kernel"):
        IdentifierConfig(grid=(("poly", 1.0),))
    with pytest.raises(ValueError, match="folds"):
        IdentifierConfig(folds=1)
