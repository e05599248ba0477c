"""The report-mode matcher (section 3 as written): its window sum, constraints and pipeline."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from ntuhr_common.errors import ConfigError
from ntuhr_vision import compiled
from ntuhr_vision.matching import MISMATCHED, VALID, MatcherConfig, compute_disparity, rgb_to_ycc
from ntuhr_vision.report_asw import _raw_volume, scaled_window
from ntuhr_vision.synthetic import step_pair

pytestmark = pytest.mark.unit

BIG = float(compiled.BIG)


def test_window_is_the_reports_32_at_320_px_scaled_with_the_width() -> None:
    assert scaled_window(33, 320) == 33
    assert scaled_window(33, 384) == 39  # Tsukuba
    assert scaled_window(33, 434) == 45  # Venus
    assert scaled_window(33, 160) == 17


def _definition(ycc_l, ycc_r, y, x, d, half, gamma_c, gamma_p, tau) -> float:
    """Yoon-Kweon's sum written out: window pixels clamped to the image, those matched left
    of the right image left out, raw cost min(|dY| + |dCb| + |dCr|, tau)."""
    h, w = ycc_l.shape[:2]
    num = den = 0.0
    for dy in range(-half, half + 1):
        for dx in range(-half, half + 1):
            qy, qx = min(max(y + dy, 0), h - 1), min(max(x + dx, 0), w - 1)
            if x + dx - d < 0:
                continue
            qxr = min(max(x - d + dx, 0), w - 1)
            wl = math.exp(-np.linalg.norm(ycc_l[qy, qx] - ycc_l[y, x]) / gamma_c)
            wr = math.exp(-np.linalg.norm(ycc_r[qy, qxr] - ycc_r[y, x - d]) / gamma_c)
            sp = math.exp(-2.0 * math.hypot(dy, dx) / gamma_p)
            e = min(float(np.abs(ycc_l[qy, qx] - ycc_r[qy, qx - d]).sum()), tau) if qx - d >= 0 else tau
            num += wl * wr * sp * e
            den += wl * wr * sp
    return num / den


def test_window_sum_equals_its_definition_at_every_candidate() -> None:
    pair = step_pair(3.0, 6.0, size=(24, 16), rng=np.random.default_rng(4))
    ycc_l, ycc_r = rgb_to_ycc(pair.left), rgb_to_ycc(pair.right)
    half, dmin, nd, gc, gp, tau = 3, 0, 8, 10.0, 5.0, 40.0
    off = np.arange(-half, half + 1)
    sp = np.exp(-2.0 * np.hypot(off[:, None], off[None, :]) / gp).astype(np.float32)
    pad_l = cv2.copyMakeBorder(ycc_l, half, half, half, half, cv2.BORDER_REPLICATE)
    pad_r = cv2.copyMakeBorder(ycc_r, half, half, half, half, cv2.BORDER_REPLICATE)
    raw = _raw_volume(ycc_l, ycc_r, dmin, nd, tau, half)
    h, w = ycc_l.shape[:2]
    cand = np.ascontiguousarray(np.broadcast_to(np.arange(nd, dtype=np.int32), (h, w, nd)))
    got = compiled.report_costs(pad_l, pad_r, raw, cand, dmin, half, np.float32(1 / gc), sp)
    for y, x in [(0, 0), (2, 5), (8, 11), (15, 23), (7, 2)]:
        for d in range(nd):
            if d > x:
                assert got[y, x, d] == BIG  # the match would leave the right image
            else:
                assert got[y, x, d] == pytest.approx(_definition(ycc_l, ycc_r, y, x, d, half, gc, gp, tau),
                                                     rel=1e-4)


def test_ordering_acts_on_the_choice_and_uniqueness_is_one_to_one() -> None:
    # one row of 8 pixels, candidates d = 0..5: every pixel's cheapest is d = 0 (cost 1),
    # pixel 6's is d = 4 (cost 0.5, its match at x - d = 2); pixels 4 and 5 have d = 2 second
    cand = np.broadcast_to(np.arange(6, dtype=np.int32), (1, 8, 6)).copy()
    costs = np.full((1, 8, 6), 5.0, np.float32)
    costs[0, :, 0] = 1.0
    costs[0, 6, 4] = 0.5
    costs[0, 4:6, 2] = 2.0
    disp, _, bad = compiled.report_select(costs, cand, 4)
    # pixels 4 and 5 at d = 0 would cross pixel 6's cheaper match (4 > 6 - 4 + 1): they take
    # their cheapest candidate that does not, d = 2
    assert disp[0].tolist() == [0, 0, 0, 0, 2, 2, 4, 0]
    # one-to-one: right pixel 2 is claimed by pixels 2, 4 and 6 (6 is the cheapest), right
    # pixel 3 by pixels 3 and 5 (3 is the cheaper)
    assert bad[0].tolist() == [False, False, True, False, True, True, False, False]
    # without the ordering constraint the crossing matches stay
    disp0, _, bad0 = compiled.report_select(costs, cand, 0)
    assert disp0[0].tolist() == [0, 0, 0, 0, 0, 0, 4, 0]
    assert bad0[0].tolist() == [False, False, True, False, False, False, False, False]


def test_report_mode_recovers_a_step_and_flags_the_occlusion() -> None:
    pair = step_pair(8.0, 20.0, size=(160, 120), rng=np.random.default_rng(7))
    res = compute_disparity(pair.left, pair.right, MatcherConfig(num_disparities=24, method="report"))
    visible = ~pair.occluded
    visible[:, :24] = False  # the left band: no match inside the right image for the box
    err = np.abs(res.disparity - pair.disparity)
    assert np.mean(err[visible] > 1) < 0.02
    # integer winners unless asked for the fit
    assert np.all(res.raw[np.isfinite(res.raw)] == np.rint(res.raw[np.isfinite(res.raw)]))
    # most of the occluded strip is caught by one-to-one uniqueness / the limits
    assert np.mean(res.labels[pair.occluded & (np.arange(160)[None, :] > 30)] == MISMATCHED) > 0.6
    assert np.mean(res.labels[visible] == VALID) > 0.9
    assert res.stats["search_fraction"] == 1.0


def test_report_mode_with_the_winner_update_candidates() -> None:
    pair = step_pair(8.0, 20.0, size=(160, 120), rng=np.random.default_rng(7))
    cfg = MatcherConfig(num_disparities=24, method="report", search="wus", levels=2, candidates=4)
    res = compute_disparity(pair.left, pair.right, cfg)
    visible = ~pair.occluded
    visible[:, :24] = False
    assert np.mean(np.abs(res.disparity - pair.disparity)[visible] > 1) < 0.02
    assert 0 < res.stats["search_fraction"] < 1


@pytest.mark.parametrize("kw", [{"report_tau": 0.0}, {"report_photometric": -1.0}, {"method": "paper"}])
def test_report_fields_are_checked(kw: dict) -> None:
    with pytest.raises(ConfigError):
        MatcherConfig(**kw)


def test_the_bringup_report_preset_selects_the_report_matcher() -> None:
    from ntuhr_bringup.config_schema import load_config
    from ntuhr_vision.stereo_node import PARAMETERS, matcher_config_from

    params = load_config("report").nodes["stereo"].parameters
    cfg = matcher_config_from({k: params.get(k, v[0]) for k, v in PARAMETERS.items()})
    assert cfg.method == "report" and cfg.window == 33 and cfg.gamma_c == 10.0
    default = load_config().nodes["stereo"].parameters
    assert matcher_config_from({k: default.get(k, v[0]) for k, v in PARAMETERS.items()}).method == "asw"


@pytest.mark.parametrize("search", ["full", "wus"])
def test_report_subpixel_fit_when_asked(search: str) -> None:
    from ntuhr_vision.synthetic import plane_pair

    pair = plane_pair(7.25, size=(96, 64), rng=np.random.default_rng(5))
    cfg = MatcherConfig(num_disparities=16, method="report", report_subpixel=True, search=search)
    res = compute_disparity(pair.left, pair.right, cfg)
    inner = np.zeros(pair.disparity.shape, bool)
    inner[8:-8, 20:-8] = True
    assert abs(float(np.median(res.disparity[inner])) - 7.25) < 0.15
