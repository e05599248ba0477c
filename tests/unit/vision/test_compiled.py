"""The compiled matcher loops against the numpy definitions they replace."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ntuhr_vision import compiled
from ntuhr_vision.matching import (
    MatcherConfig,
    RecursiveFilter,
    _border_cost,
    _features,
    _Level,
    _recursive_links,
    _right_from_left,
    _wta,
    cost_volume,
    rgb_to_ycc,
)
from ntuhr_vision.synthetic import step_pair

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[3]


def _numpy_reference(pair, cfg: MatcherConfig):
    """Raw volume, separable recursion (numpy), impossible disparities, WTA: the definition."""
    fl, fr = _features(pair.left, cfg.chroma_weight), _features(pair.right, cfg.chroma_weight)
    vol = cost_volume(fl, fr, cfg.min_disparity, cfg.num_disparities, cfg)
    agg = np.ascontiguousarray(
        RecursiveFilter(rgb_to_ycc(pair.left), cfg.recursive_gamma_c, cfg.recursive_gamma_p).filter(vol))
    x = np.arange(agg.shape[1])[None, :, None]
    d = cfg.min_disparity + np.arange(cfg.num_disparities)[None, None, :]
    agg[np.broadcast_to(d > x, agg.shape)] = np.float32(1e6)
    level = _Level(cfg.min_disparity, agg)
    return level, fl, fr


@pytest.mark.parametrize("kw", [{}, {"min_disparity": 3, "uniqueness": 0.1},
                                {"subpixel_fit": "parabola", "num_disparities": 17}])
def test_fused_aggregation_and_winners_equal_the_numpy_recursion(kw: dict) -> None:
    pair = step_pair(7.0, 18.0, size=(96, 64), rng=np.random.default_rng(1))
    cfg = MatcherConfig(num_disparities=kw.pop("num_disparities", 24), **kw)
    level, fl, fr = _numpy_reference(pair, cfg)
    want_disp, want_cost, want_nu = _wta(level, cfg)
    av, ah, nv, nh = _recursive_links(rgb_to_ycc(pair.left), cfg)
    h, w = want_disp.shape
    disp, cost, nu, disp_r = compiled.aggregate_wta(
        fl, fr, cfg.min_disparity, cfg.num_disparities, np.float32(cfg.alpha),
        np.float32((1 - cfg.alpha) * cfg.tau_color), np.float32(cfg.tau_grad), _border_cost(cfg),
        av, nv, ah, nh, np.zeros((h, w, 0), np.int32), np.float32(cfg.uniqueness), True,
        cfg.subpixel_fit == "equiangular", True)
    np.testing.assert_allclose(cost, want_cost, rtol=1e-4)
    # the same winners (float rounding may swap near-ties: allow a handful of pixels)
    assert np.mean(np.abs(disp - want_disp) > 1e-3) < 1e-3
    assert np.mean(nu != want_nu) < 1e-3
    assert np.mean(disp_r != _right_from_left(level)) < 1e-3


@pytest.mark.parametrize("h, w, nd", [(1, 30, 8), (7, 25, 12), (8, 40, 9), (21, 11, 16), (33, 50, 24)])
def test_fused_kernel_at_any_size_equals_the_numpy_recursion(h: int, w: int, nd: int) -> None:
    """Heights below, at and across the kernel's 8-row blocks, widths below the range."""
    rng = np.random.default_rng(h * 100 + w)
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    right = np.roll(left, -3, axis=1)
    pair = type("Pair", (), {"left": left, "right": right})
    cfg = MatcherConfig(num_disparities=nd, min_disparity=1, subpixel=False)
    level, fl, fr = _numpy_reference(pair, cfg)
    want_disp, want_cost, _ = _wta(level, cfg)
    av, ah, nv, nh = _recursive_links(rgb_to_ycc(left), cfg)
    disp, cost, _, disp_r = compiled.aggregate_wta(
        fl, fr, 1, nd, np.float32(cfg.alpha), np.float32((1 - cfg.alpha) * cfg.tau_color),
        np.float32(cfg.tau_grad), _border_cost(cfg), av, nv, ah, nh, np.zeros((h, w, 0), np.int32),
        np.float32(0), False, True, True)
    np.testing.assert_allclose(cost, want_cost, rtol=1e-4)
    # the same winners wherever the best is clearly apart from the runner-up
    srt = np.sort(level.cost, axis=2)
    clear = srt[:, :, 1] - srt[:, :, 0] > 1e-3 * srt[:, :, 0] + 1e-6
    np.testing.assert_array_equal(disp[clear], want_disp[clear])
    assert np.all((disp >= 1) & (disp <= nd))
    # the right view: a winner as cheap as the reference's (C_R(xr, d) = C_L(xr + d, d))
    ys, xr = np.mgrid[:h, :w]

    def right_cost(d: np.ndarray) -> np.ndarray:
        d = d.astype(int)
        x = np.minimum(xr + d, w - 1)
        return np.where(xr + d < w, level.cost[ys, x, np.clip(d - 1, 0, nd - 1)], np.float32(1e6))

    np.testing.assert_allclose(right_cost(disp_r), right_cost(_right_from_left(level)), rtol=1e-4)


def test_winners_among_candidates_only() -> None:
    pair = step_pair(7.0, 18.0, size=(96, 64), rng=np.random.default_rng(2))
    cfg = MatcherConfig(num_disparities=24, subpixel=False)
    level, fl, fr = _numpy_reference(pair, cfg)
    h, w = level.cost.shape[:2]
    cand = np.stack([np.full((h, w), 3), np.full((h, w), 11), np.full((h, w), -1)], axis=2).astype(np.int32)
    av, ah, nv, nh = _recursive_links(rgb_to_ycc(pair.left), cfg)
    disp, cost, _, _ = compiled.aggregate_wta(
        fl, fr, 0, 24, np.float32(cfg.alpha), np.float32((1 - cfg.alpha) * cfg.tau_color),
        np.float32(cfg.tau_grad), _border_cost(cfg), av, nv, ah, nh, cand, np.float32(0), False, True, False)
    want = np.where(level.cost[:, :, 3] <= level.cost[:, :, 11], 3.0, 11.0)
    assert set(np.unique(disp)) <= {0.0, 3.0, 11.0}  # 0: columns that admit neither
    inside = np.arange(w)[None, :] >= 11
    assert np.mean((disp == want)[np.broadcast_to(inside, disp.shape)]) > 0.999
    np.testing.assert_array_equal(_wta(level, cfg, cand)[0][:, 11:], disp[:, 11:])


def test_exact_weights_at_candidates_equal_the_full_window_sum() -> None:
    """search="wus" with aggregation="exact" evaluates Yoon-Kweon's sum at the candidates only:
    handed every disparity, it must find the full volume's winners and costs."""
    from ntuhr_vision.matching import aggregate_exact

    pair = step_pair(4.0, 9.0, size=(64, 48), rng=np.random.default_rng(2))
    cfg = MatcherConfig(num_disparities=12, min_disparity=2, aggregation="exact", window=7, gamma_p=4.5)
    fl, fr = _features(pair.left, 1.0), _features(pair.right, 1.0)
    yl, yr = rgb_to_ycc(pair.left), rgb_to_ycc(pair.right)
    ref = aggregate_exact(cost_volume(fl, fr, 2, 12, cfg), yl, yr, 2, cfg)
    h, w = ref.shape[:2]
    off = np.arange(-3, 4)
    sp = np.exp(-2 * np.hypot(off[:, None], off[None, :]) / cfg.gamma_p).astype(np.float32)
    cand = np.broadcast_to(np.arange(2, 14, dtype=np.int32), (h, w, 12)).copy()
    disp, cost, _ = compiled.asw_at_candidates(
        yl, yr, fl, fr, cand, 2, 12, 3, np.float32(1 / cfg.gamma_c), sp, np.float32(cfg.alpha),
        np.float32((1 - cfg.alpha) * cfg.tau_color), np.float32(cfg.tau_grad), _border_cost(cfg),
        np.float32(0), False, True)
    admitted = np.where(2 + np.arange(12)[None, None, :] <= np.arange(w)[None, :, None], ref, np.inf)
    np.testing.assert_allclose(cost[:, 13:], admitted.min(axis=2)[:, 13:], rtol=1e-4)
    assert np.mean(disp[:, 13:] == (2 + admitted.argmin(axis=2))[:, 13:]) > 0.999


def test_recursive_links_equal_the_numpy_filter() -> None:
    rgb = np.random.default_rng(4).integers(0, 256, (30, 41, 3), dtype=np.uint8)
    ref = RecursiveFilter(rgb_to_ycc(rgb), 20.0, 16.5)
    av, ah, nv, nh = compiled.recursive_links(rgb_to_ycc(rgb), np.float32(math.exp(-1 / 16.5)),
                                              np.float32(1 / 20.0))
    # (the link into the first row / column is never used)
    np.testing.assert_allclose(av[1:], ref.av[1:, :, 0], rtol=1e-5)
    np.testing.assert_allclose(ah[:, 1:], ref.ah_t[1:, :, 0].T, rtol=1e-5)
    np.testing.assert_allclose(nv, ref.inv_norm_v, rtol=1e-5)
    np.testing.assert_allclose(nh, ref.inv_norm_h.T, rtol=1e-5)


@pytest.mark.slow
def test_compiling_is_said_once_and_cached(tmp_path: Path) -> None:
    """A fresh cache: the first process compiles and says so on stderr; the next one loads."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(ROOT)}
    code = "from ntuhr_vision import compiled; print(compiled.ensure_compiled())"
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           timeout=280, check=True) for _ in range(2)]
    assert "compiled" in runs[0].stderr and str(tmp_path) in runs[0].stderr
    assert "compiled" not in runs[1].stderr
    assert float(runs[1].stdout) < float(runs[0].stdout)
