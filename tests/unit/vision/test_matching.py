"""Matching core: synthetic pairs with known disparity (planes, steps, slants, texture)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntuhr_common.errors import ConfigError
from ntuhr_vision.errors import InvalidImageError
from ntuhr_vision.matching import (
    MISMATCHED,
    OCCLUDED,
    OUT_OF_VIEW,
    VALID,
    GuidedFilter,
    MatcherConfig,
    RecursiveFilter,
    compute_disparity,
    fill_invalid,
    lr_consistency,
    ordering_violations,
    postprocess,
    rgb_to_ycc,
    weighted_median,
)
from ntuhr_vision.synthetic import Layer, plane_pair, render_layers, step_pair

pytestmark = pytest.mark.unit

FAST = MatcherConfig(num_disparities=48)


def _bad(disp: np.ndarray, truth: np.ndarray, mask: np.ndarray, tol: float = 1.0) -> float:
    err = np.abs(disp[mask] - truth[mask])
    return float(np.mean(~(err <= tol)))


@pytest.mark.parametrize("aggregation", ["recursive", "guided"])
@pytest.mark.parametrize("d", [7.0, 17.25, 33.5])
def test_textured_plane_disparity_within_tolerance(aggregation: str, d: float) -> None:
    pair = plane_pair(d, rng=np.random.default_rng(int(d * 4)))
    res = compute_disparity(pair.left, pair.right, replace(FAST, aggregation=aggregation))
    inner = np.zeros(pair.disparity.shape, bool)
    inner[8:-8, int(d) + 8 : -8] = True  # pixels whose match lies inside the right image
    assert _bad(res.disparity, pair.disparity, inner) < 0.01
    assert abs(float(np.median(res.disparity[inner])) - d) < 0.2  # sub-pixel, not integer
    # the left border sees nothing of the right image: labelled, then filled
    assert np.mean(res.labels[:, : int(d) - 1] != VALID) > 0.95


def test_step_edges_and_occlusions_found_by_lr_check() -> None:
    pair = step_pair(10.0, 30.0, rng=np.random.default_rng(3))
    res = compute_disparity(pair.left, pair.right, FAST)
    visible = ~pair.occluded
    assert _bad(res.disparity, pair.disparity, visible) < 0.01
    # nearly every truly occluded pixel is flagged (LR check or out of view) ...
    flagged = res.labels != VALID
    assert flagged[pair.occluded].mean() > 0.95
    # ... and few visible pixels are
    assert flagged[visible].mean() < 0.03
    # the occluded strip left of the box was filled with the background, not the box
    strip = pair.occluded[:, 40:]
    assert np.median(res.disparity[:, 40:][strip]) == pytest.approx(10.0, abs=1.0)
    assert set(np.unique(res.labels)) <= {VALID, OCCLUDED, MISMATCHED, OUT_OF_VIEW}


def test_slanted_plane_follows_the_gradient() -> None:
    pair = render_layers([Layer(6.0, dx=0.06)], (320, 240), np.random.default_rng(5))
    res = compute_disparity(pair.left, pair.right, FAST)
    inner = np.zeros(pair.disparity.shape, bool)
    inner[8:-8, 40:-8] = True
    assert _bad(res.disparity, pair.disparity, inner) < 0.02


def test_disparity_stays_in_search_range() -> None:
    pair = step_pair(12.0, 25.0, rng=np.random.default_rng(9))
    cfg = MatcherConfig(num_disparities=24, min_disparity=8)
    res = compute_disparity(pair.left, pair.right, cfg)
    d = res.disparity[np.isfinite(res.disparity)]
    assert d.min() >= cfg.min_disparity - 0.5 and d.max() <= cfg.max_disparity + 0.5
    assert np.isnan(res.raw[res.labels != VALID]).all()
    assert np.isfinite(res.raw[res.labels == VALID]).all()


def test_mirror_lr_and_winner_update_agree_with_truth() -> None:
    pair = step_pair(8.0, 20.0, rng=np.random.default_rng(11))
    visible = ~pair.occluded
    for cfg in (replace(FAST, lr_mode="mirror"), replace(FAST, search="wus", lr_mode="mirror"),
                replace(FAST, search="wus", candidates=1), replace(FAST, search="wus", aggregation="guided"),
                MatcherConfig(num_disparities=48, search="wus", aggregation="exact", window=9, gamma_p=4.5)):
        res = compute_disparity(pair.left, pair.right, cfg)
        assert _bad(res.disparity, pair.disparity, visible) < 0.03, cfg
        assert 0 < res.stats["search_fraction"] <= 1 and (res.stats["search_fraction"] < 1) == (
            cfg.search == "wus"), cfg


def test_exact_support_weights_on_a_small_pair() -> None:
    pair = step_pair(4.0, 9.0, size=(64, 48), rng=np.random.default_rng(2))
    cfg = MatcherConfig(num_disparities=12, aggregation="exact", window=9, gamma_p=4.5)
    res = compute_disparity(pair.left, pair.right, cfg)
    assert _bad(res.disparity, pair.disparity, ~pair.occluded) < 0.05


def test_sgbm_backend_runs_and_fills() -> None:
    pair = step_pair(10.0, 30.0, rng=np.random.default_rng(4))
    res = compute_disparity(pair.left, pair.right, replace(FAST, method="sgbm"))
    assert res.disparity.shape == pair.disparity.shape
    assert _bad(res.disparity, pair.disparity, ~pair.occluded) < 0.05


def test_grey_images_are_accepted() -> None:
    pair = plane_pair(12.0, size=(96, 64))
    res = compute_disparity(pair.left[..., 1], pair.right[..., 1], MatcherConfig(num_disparities=24))
    assert np.median(res.disparity[:, 30:]) == pytest.approx(12.0, abs=0.3)


def test_bad_inputs_raise() -> None:
    a = np.zeros((40, 50, 3), np.uint8)
    with pytest.raises(InvalidImageError, match="differ in size"):
        compute_disparity(a, np.zeros((40, 52, 3), np.uint8))
    with pytest.raises(InvalidImageError, match="dtype float32"):
        compute_disparity(a.astype(np.float32), a)
    with pytest.raises(InvalidImageError, match="shape"):
        compute_disparity(np.zeros((40, 50, 4), np.uint8), a)
    with pytest.raises(InvalidImageError, match="smaller than 8x8"):
        compute_disparity(a[:4], a[:4])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_disparities": 1}, "num_disparities"),
        ({"min_disparity": -1}, "min_disparity"),
        ({"method": "bm"}, "method"),
        ({"aggregation": "box"}, "aggregation"),
        ({"window": 32}, "window"),
        ({"alpha": 1.5}, "alpha"),
        ({"gamma_c": 0.0}, "gamma_c"),
        ({"levels": 9}, "levels"),
        ({"levels": 0}, "levels"),
        ({"search": "tss"}, "search"),
        ({"candidates": 17}, "candidates"),
        ({"median_size": 4}, "median_size"),
        ({"lr_mode": "both"}, "lr_mode"),
        ({"uniqueness": 1.0}, "uniqueness"),
        ({"wm_radius": -1}, "wm_radius"),
        ({"report_wm_radius": 65}, "wm_radius"),
    ],
)
def test_config_rejects_out_of_range(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        MatcherConfig(**kwargs)


def test_ycc_of_grey_has_neutral_chroma() -> None:
    grey = np.full((4, 4, 3), 77, np.uint8)
    ycc = rgb_to_ycc(grey)
    assert np.allclose(ycc[..., 0], 77, atol=1)
    assert np.allclose(ycc[..., 1:], 128, atol=1)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_aggregators_preserve_constants(seed: int) -> None:
    """Support weights are normalised: a constant cost stays constant."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (20, 24, 3), dtype=np.uint8)
    const = np.full((20, 24, 5), 3.5, np.float32)
    rec = RecursiveFilter(rgb_to_ycc(rgb), 20.0, 8.0).filter(const.copy())
    assert np.allclose(rec, 3.5, atol=1e-4)
    gf = GuidedFilter(rgb.astype(np.float32) / 255, 3, 1e-3).filter(const)
    assert np.allclose(gf, 3.5, atol=1e-3)


def test_recursive_filter_stops_at_colour_edges() -> None:
    rgb = np.zeros((10, 40, 3), np.uint8)
    rgb[:, 20:] = 255
    cost = np.zeros((10, 40, 1), np.float32)
    cost[:, 20:] = 1.0
    out = RecursiveFilter(rgb_to_ycc(rgb), 10.0, 16.0).filter(cost)
    assert out[:, :19].max() < 1e-3 and out[:, 21:].min() > 0.999


def test_lr_consistency_and_ordering() -> None:
    left = np.full((3, 20), 5.0, np.float32)
    right = np.full((3, 20), 5.0, np.float32)
    right[:, 8] = 9.0  # the right view disagrees where left pixel 13 lands
    bad = lr_consistency(left, right, 1.0)
    assert bad[:, :5].all()  # matches outside the right image
    assert bad[:, 13].all() and not bad[:, 6:13].any() and not bad[:, 14:].any()
    disp = np.full((1, 10), 2.0, np.float32)
    disp[0, 5] = 6.0  # x - d: 4 3 ... pixel 5 maps to -1 < pixel 4's 2: crossing
    cost = np.ones((1, 10), np.float32)
    cost[0, 5] = 5.0
    viol = ordering_violations(disp, cost, 4)
    assert viol[0, 5] and viol.sum() == 1


def test_fill_takes_the_background_side() -> None:
    d = np.array([[20, 20, 0, 0, 5, 5, 0, 7]], np.float32)
    invalid = d == 0
    out = fill_invalid(d, invalid)
    assert out.tolist() == [[20, 20, 5, 5, 5, 5, 5, 7]]
    assert np.isnan(fill_invalid(d, np.ones_like(invalid))).all()


def test_weighted_median_equals_its_definition() -> None:
    """Each pixel's level is where the guided filter's weights, summed over the levels in
    order, reach half of the weight of the pixels that vote (the kernel built column by
    column from filtered unit images); NaN pixels do not vote."""
    rng = np.random.default_rng(3)
    h, w, dmin, nd, radius, eps = 7, 9, 2, 6, 2, 1e-2
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    disp = rng.uniform(dmin - 0.4, dmin + nd - 0.6, (h, w)).astype(np.float32)
    disp[1, 3] = disp[5, 0] = np.nan
    gf = GuidedFilter(rgb.astype(np.float32) / 255, radius, eps)
    kernel = np.zeros((h * w, h * w))
    for j in range(h * w):
        unit = np.zeros((h, w, 2), np.float32)
        unit.reshape(-1, 2)[j] = 1.0
        kernel[:, j] = gf.filter(unit)[..., 0].ravel()
    levels = np.rint(disp).ravel()
    votes = np.isfinite(levels)
    expect = np.empty(h * w)
    for i in range(h * w):
        half = 0.5 * kernel[i, votes].sum()
        expect[i] = next(lv for lv in range(dmin, dmin + nd) if kernel[i, votes & (levels <= lv)].sum() >= half)
    got = weighted_median(disp, rgb, dmin, nd, radius, eps, chunk=4)
    assert np.array_equal(got.ravel(), expect)
    assert np.isnan(weighted_median(np.full((h, w), np.nan, np.float32), rgb, dmin, nd, radius, eps)).all()


def test_weighted_median_restores_a_filled_strip_of_the_foreground() -> None:
    """A foreground strip wider than half the median window, wrongly filled with the
    background: the colour-weighted median takes it back, the plain median cannot."""
    h, w = 24, 40
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, :20] = (200, 60, 40)
    rgb[:, 20:] = (30, 90, 200)
    dense = np.where(np.arange(w) < 20, 12.0, 4.0)[None, :].repeat(h, 0).astype(np.float32)
    dense[:, 12:20] = np.nan  # flagged foreground, the scanline fill gives it the background's 4
    cfg = MatcherConfig(num_disparities=16, median_size=5)
    plain = postprocess(dense, rgb, cfg)
    weighted = postprocess(dense, rgb, replace(cfg, wm_radius=9))
    assert (plain[:, 14:20] == 4).all()
    assert (weighted[:, 12:20] == 12).all() and (weighted[:, 20:] == 4).all()
    assert np.array_equal(postprocess(dense, rgb, replace(cfg, method="report")), weighted)


def test_exact_aggregation_equals_the_yoon_kweon_sum() -> None:
    """The vectorised window loop against the definition, pixel by pixel."""
    import math

    from ntuhr_vision.matching import _features, aggregate_exact, cost_volume

    pair = step_pair(4.0, 9.0, size=(64, 48), rng=np.random.default_rng(2))
    cfg = MatcherConfig(num_disparities=12, min_disparity=2, aggregation="exact", window=7, gamma_p=4.5)
    vol = cost_volume(_features(pair.left, 1.0), _features(pair.right, 1.0), 2, 12, cfg)
    yl, yr = rgb_to_ycc(pair.left), rgb_to_ycc(pair.right)
    fast = aggregate_exact(vol, yl, yr, 2, cfg)
    h, w, _ = vol.shape

    def definition(y: int, x: int, k: int) -> float:
        d, num, den = 2 + k, 0.0, 0.0
        for dy in range(-3, 4):
            for dx in range(-3, 4):
                qy, qx = min(max(y + dy, 0), h - 1), min(max(x + dx, 0), w - 1)
                sp = math.exp(-math.hypot(dy, dx) / cfg.gamma_p)
                wl = math.exp(-np.linalg.norm(yl[qy, qx] - yl[y, x]) / cfg.gamma_c) * sp
                rq = min(max(x - d + dx, 0), w - 1)
                wr = math.exp(-np.linalg.norm(yr[qy, rq] - yr[y, x - d]) / cfg.gamma_c) * sp
                num += wl * wr * vol[qy, qx, k]
                den += wl * wr
        return num / den

    for y, x, k in [(10, 30, 3), (20, 40, 0), (5, 50, 11), (30, 20, 7), (0, 14, 11)]:
        assert fast[y, x, k] == pytest.approx(definition(y, x, k), rel=1e-4)


@pytest.mark.parametrize("aggregation", ["recursive", "guided"])
def test_uniqueness_flags_repetitive_texture(aggregation: str) -> None:
    """A periodic pattern matches equally well one period apart: not unique."""
    row = np.tile(np.array([127, 197, 227, 197, 127, 56, 27, 56], np.uint8), 40)  # exactly periodic
    left = np.repeat(np.repeat(row[None, :, None], 96, axis=0), 3, axis=2)
    right = np.roll(left, -3, axis=1)  # disparity 3, and 11, 19, ...
    cfg = MatcherConfig(num_disparities=24, aggregation=aggregation, uniqueness=0.05,
                        photometric_threshold=0, chromatic_threshold=0)
    res = compute_disparity(left, right, cfg)
    # far from the left border, whose impossible matches the recursive support still sees
    inner = res.labels[10:-10, 200:-10]
    assert np.mean(inner == MISMATCHED) > 0.8
    textured = plane_pair(9.0, size=(160, 96), rng=np.random.default_rng(0))
    res = compute_disparity(textured.left, textured.right, cfg)
    assert np.mean(res.labels[10:-10, 40:-10] == MISMATCHED) < 0.05


def test_left_band_pixels_of_a_far_surface_are_out_of_view() -> None:
    from ntuhr_vision.matching import left_band_out_of_view

    disp = np.full((2, 40), 12.0, np.float32)
    disp[:, :5] = 1.0  # spurious small winners where the search was cut short
    valid = np.ones_like(disp, bool)
    mask = left_band_out_of_view(disp, valid, 20)
    assert mask[:, :12].all() and not mask[:, 12:].any()
    valid[1, 20:30] = False  # the reference is the first valid pixel right of the band
    disp[1, 30] = 3.0
    assert left_band_out_of_view(disp, valid, 20)[1].tolist() == [True] * 3 + [False] * 37


def test_winner_update_hands_its_candidates_to_the_aggregation() -> None:
    """With search="wus" every winner is one of the k best block-SAD disparities."""
    from ntuhr_vision.wus import wus_candidates

    pair = plane_pair(20.0, size=(160, 120), rng=np.random.default_rng(8))
    cfg = MatcherConfig(num_disparities=48, search="wus", levels=2, candidates=3, subpixel=False,
                        fill_occlusions=False, lr_check=False)
    res = compute_disparity(pair.left, pair.right, cfg)
    cand = wus_candidates(pair.left, pair.right, 0, 48, 2, 3).disparities
    ok = np.isfinite(res.disparity) & (cand[:, :, 0] >= 0)
    assert (res.disparity[..., None] == cand).any(axis=2)[ok].all()
    assert np.median(res.disparity[:, 40:]) == pytest.approx(20.0, abs=0.2)
    assert res.stats["search_fraction"] < 0.5
    assert compute_disparity(pair.left, pair.right, replace(cfg, search="full")).stats == {"search_fraction": 1.0}
