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


# What the default matcher reaches here (bad-1 non-occluded, %; official masks for tsukuba and
# venus), with a little headroom; measured (benchmarks/results/stereo.json): tsukuba 2.93,
# venus 1.02, motorcycle 5.42 (SGBM HH, same pixels and post-processing: 3.46, 2.11, 6.91).
REACHED = {"tsukuba": 3.2, "venus": 1.3, "motorcycle": 5.8}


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
    assert ours["masks"] == ("derived" if name == "motorcycle" else "official")
    if "bad1_disc" in ours:
        assert ours["bad1_disc"] < sgbm["bad1_disc"]


def test_official_masks_are_read_as_greyscale_and_disc_counts_only_255(tmp_path) -> None:
    import json

    import cv2

    from ntuhr_vision.synthetic import step_pair

    pair = step_pair(6.0, 14.0, size=(64, 48), rng=np.random.default_rng(1))
    for name, img in (("left.png", pair.left), ("right.png", pair.right)):
        cv2.imwrite(str(tmp_path / name), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "gt.png"), np.rint(pair.disparity * 4).astype(np.uint16))
    # palette PNGs as Middlebury ships them: 0 / 128 / 255 through a colour table
    from PIL import Image

    disc = np.full((48, 64), 128, np.uint8)
    disc[:, 30:34] = 255
    disc[:4] = 0
    for name, arr in (("nonocc.png", np.where(disc > 0, 255, 0)), ("all.png", np.full((48, 64), 255)),
                      ("disc.png", disc)):
        im = Image.fromarray(arr.astype(np.uint8)).convert("P")
        im.save(tmp_path / name)
    meta = {"name": "tiny", "gt": "gt.png", "gt_scale": 4, "ndisp": 16, "mask_nonocc_official": "nonocc.png",
            "mask_all_official": "all.png", "mask_disc_official": "disc.png"}
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    s = load_set(tmp_path)
    assert s.masks == "official" and s.label == "tiny"
    assert s.mask_disc is not None and s.mask_disc.sum() == 4 * 44
    assert s.mask_nonocc.sum() == 64 * 44 and s.mask_all.all()
    out = score(pair.disparity.astype(np.float32), s)
    assert out["bad1_nonocc"] == out["bad1_disc"] == 0.0 and out["masks"] == "official"
