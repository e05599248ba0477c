"""Middlebury evaluation: metric on known inputs; data-marked accuracy on ../shared/data/stereo."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ntuhr_vision.errors import InvalidImageError
from ntuhr_vision.evaluation import bad_pixels, load_set, score
from ntuhr_vision.matching import MatcherConfig, compute_disparity

pytestmark = pytest.mark.unit


def test_bad_pixels_counts_missing_estimates_as_bad() -> None:
    gt = np.full((2, 5), 10.0, np.float32)
    disp = np.array([[10.0, 10.9, 11.5, np.nan, 7.0], [10, 10, 10, 10, 10]], np.float32)
    mask = np.zeros((2, 5), bool)
    mask[0] = True
    assert bad_pixels(disp, gt, mask, 1.0) == pytest.approx(60.0)
    assert bad_pixels(disp, gt, mask, 2.0) == pytest.approx(40.0)
    with pytest.raises(InvalidImageError, match="empty"):
        bad_pixels(disp, gt, np.zeros_like(mask))
    with pytest.raises(InvalidImageError, match="differ"):
        bad_pixels(disp[:, :4], gt, mask)


# What the default matcher reaches here (bad-1 non-occluded, %), with a little headroom;
# measured: tsukuba 2.76, venus 0.95, motorcycle 5.43 (SGBM HH, same post-processing: 3.21, 2.14, 6.91).
REACHED = {"tsukuba": 3.1, "venus": 1.3, "motorcycle": 5.8}


@pytest.mark.data
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(REACHED))
def test_middlebury_accuracy_beats_sgbm(shared_data, name: str) -> None:
    folder = shared_data / "stereo" / name
    if not folder.is_dir():
        pytest.skip(f"{folder} missing")
    s = load_set(folder)
    cfg = MatcherConfig(num_disparities=s.ndisp)
    ours = score(compute_disparity(s.left, s.right, cfg).disparity, s)
    sgbm = score(compute_disparity(s.left, s.right, replace(cfg, method="sgbm")).disparity, s)
    assert ours["bad1_nonocc"] < REACHED[name]
    assert ours["bad1_nonocc"] < sgbm["bad1_nonocc"]
    assert ours["bad1_all"] < sgbm["bad1_all"]
    assert ours["bad1_nonocc"] <= ours["bad1_all"] and ours["bad2_nonocc"] <= ours["bad1_nonocc"]
