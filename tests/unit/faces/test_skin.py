import numpy as np
import pytest

from ntuhr_faces.errors import BadImage, TrainingError
from ntuhr_faces.skin import HsvLimits, SkinModel
from ntuhr_faces.synthetic import render_blobs, skin_bgr

pytestmark = pytest.mark.unit


def test_probability_peaks_on_skin_and_vanishes_on_grey():
    rng = np.random.default_rng(0)
    img = render_blobs((60, 80), [(40, 30)], rng, axes=(10, 12), noise=0)
    p = SkinModel().probability(img)
    assert p.shape == (60, 80) and p.dtype == np.uint8
    assert p[30, 40] > 200
    assert p[2, 2] < 10


def test_hsv_restrictions_drop_dark_grey_and_overbright_pixels():
    skin = np.array(skin_bgr(), np.uint8)
    img = np.zeros((1, 4, 3), np.uint8)
    img[0, 0] = skin
    img[0, 1] = (skin * 0.1).astype(np.uint8)  # very dark: same hue, V < v_min
    img[0, 2] = (128, 128, 128)  # grey: S = 0
    img[0, 3] = (255, 255, 255)  # over-bright
    p = SkinModel().probability(img)
    assert p[0, 0] > 200
    assert list(p[0, 1:]) == [0, 0, 0]


def test_fit_recovers_the_sample_chrominance():
    rng = np.random.default_rng(1)
    base = np.array(skin_bgr(160), int)
    px = np.clip(base + rng.integers(-4, 5, (500, 3)), 0, 255).astype(np.uint8)
    m = SkinModel.fit(px)
    assert m.n_samples == 500
    p = m.probability(base.astype(np.uint8).reshape(1, 1, 3))
    assert p[0, 0] > 230
    # a fitted model is tighter than the prior: blue-ish pixels are far from it
    assert m.probability(np.uint8([[[200, 120, 90]]]))[0, 0] < 5


def test_round_trip_through_dict():
    m = SkinModel.fit(np.full((100, 3), skin_bgr(), np.uint8))
    m2 = SkinModel.from_dict(m.to_dict())
    assert m2.mean_cbcr == pytest.approx(m.mean_cbcr)
    assert m2.hsv == m.hsv


def test_bad_inputs():
    with pytest.raises(BadImage, match="colour array"):
        SkinModel().probability(np.zeros((4, 4), np.uint8))
    with pytest.raises(BadImage, match="empty"):
        SkinModel().probability(np.zeros((0, 4, 3), np.uint8))
    with pytest.raises(BadImage, match="uint8"):
        SkinModel().probability(np.zeros((4, 4, 3), np.float32))
    with pytest.raises(TrainingError, match="pass the HSV limits"):
        SkinModel.fit(np.full((100, 3), 128, np.uint8))
    with pytest.raises(ValueError, match="positive definite"):
        SkinModel(cov_cbcr=((1.0, 2.0), (2.0, 1.0)))
    with pytest.raises(ValueError, match="below v_max"):
        HsvLimits(v_min=200, v_max=100)


def test_merge_is_the_moment_matched_pool():
    a = SkinModel((110.0, 150.0), ((10.0, 0.0), (0.0, 10.0)))
    b = SkinModel((120.0, 140.0), ((20.0, 0.0), (0.0, 20.0)))
    m = a.merged(b, 0.5)
    assert m.mean_cbcr == pytest.approx((115.0, 145.0))
    # average covariance plus the spread of the means
    assert m.cov_cbcr[0][0] == pytest.approx(15.0 + 25.0)
    assert m.cov_cbcr[0][1] == pytest.approx(-25.0)
    assert a.merged(b, 0.0).mean_cbcr == pytest.approx(a.mean_cbcr)
    assert a.mahalanobis(a.mean_cbcr) == 0.0
    with pytest.raises(ValueError, match="merge weight"):
        a.merged(b, 1.5)
