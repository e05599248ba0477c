"""``ntuhr stereo`` subcommands on generated data."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from ntuhr_bringup.cli import main
from ntuhr_vision.synthetic import step_pair

pytestmark = pytest.mark.unit


def _write_pair(tmp_path, size=(160, 120)):
    pair = step_pair(6.0, 14.0, size=size, rng=np.random.default_rng(0))
    lp, rp = tmp_path / "l.png", tmp_path / "r.png"
    cv2.imwrite(str(lp), cv2.cvtColor(pair.left, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(rp), cv2.cvtColor(pair.right, cv2.COLOR_RGB2BGR))
    return pair, lp, rp


@pytest.mark.parametrize("suffix", [".npy", ".png", ".pfm"])
def test_disparity_writes_the_map(tmp_path, suffix, capsys) -> None:
    pair, lp, rp = _write_pair(tmp_path)
    out = tmp_path / f"d{suffix}"
    assert main(["stereo", "disparity", "--left", str(lp), "--right", str(rp), "--max-disp", "24",
                 "--out", str(out)]) == 0
    if suffix == ".npy":
        disp = np.load(out)
    elif suffix == ".png":
        disp = cv2.imread(str(out), cv2.IMREAD_UNCHANGED).astype(np.float32) / 256.0
    else:
        disp = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    visible = ~pair.occluded
    assert np.mean(np.abs(disp[visible] - pair.disparity[visible]) <= 1) > 0.97
    assert "matched before filling" in capsys.readouterr().out


def test_disparity_with_the_report_method(tmp_path, capsys) -> None:
    pair, lp, rp = _write_pair(tmp_path)
    out = tmp_path / "d.npy"
    assert main(["stereo", "disparity", "--left", str(lp), "--right", str(rp), "--max-disp", "24",
                 "--method", "report", "--out", str(out)]) == 0
    disp = np.load(out)
    visible = ~pair.occluded
    visible[:, :24] = False
    assert np.mean(np.abs(disp[visible] - pair.disparity[visible]) <= 1) > 0.97


def test_disparity_bad_input_exits_2(tmp_path, capsys) -> None:
    _, lp, rp = _write_pair(tmp_path)
    assert main(["stereo", "disparity", "--left", str(lp), "--right", str(rp), "--out",
                 str(tmp_path / "d.txt")]) == 2
    assert "use .npy, .pfm or .png" in capsys.readouterr().err
    assert main(["stereo", "disparity", "--left", str(tmp_path / "none.png"), "--right", str(rp),
                 "--out", str(tmp_path / "d.npy")]) == 2
    assert "cannot read image" in capsys.readouterr().err


def test_eval_json_has_the_documented_fields(tmp_path, capsys) -> None:
    pair = step_pair(6.0, 14.0, size=(128, 96), rng=np.random.default_rng(1))
    d = tmp_path / "synthetic"
    d.mkdir()
    cv2.imwrite(str(d / "left.png"), cv2.cvtColor(pair.left, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(d / "right.png"), cv2.cvtColor(pair.right, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(d / "gt.png"), np.rint(pair.disparity * 4).astype(np.uint16))
    cv2.imwrite(str(d / "mask_all.png"), np.full(pair.disparity.shape, 255, np.uint8))
    cv2.imwrite(str(d / "mask_nonocc.png"), np.where(pair.occluded, 0, 255).astype(np.uint8))
    meta = {"name": "synthetic", "left": "left.png", "right": "right.png",
            "gt": "gt.png", "gt_scale": 4, "gt_invalid": "0", "ndisp": 20}
    (d / "meta.json").write_text(json.dumps(meta))
    assert main(["stereo", "eval", str(d), "--baseline", "sgbm", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (entry,) = doc["sets"]
    assert entry["name"] == "synthetic" and entry["masks"] == "derived"
    for block in ("method", "sgbm"):
        for key in ("bad1_nonocc", "bad1_all", "bad2_nonocc", "ms_per_frame", "ms_per_frame_320x240"):
            assert key in entry[block]
        assert entry[block]["masks"] == "derived" and "bad1_disc" not in entry[block]
        assert 0 <= entry[block]["bad2_nonocc"] <= entry[block]["bad1_nonocc"] <= 100
        assert entry[block]["ms_per_frame"] > 0
    assert entry["method"]["bad1_nonocc"] < 2.0
    assert entry["method"]["search_fraction"] == 1.0 and "search_fraction" not in entry["sgbm"]
    # official masks named in meta.json win; disc.png-style 0 / 128 / 255 values: 255 counts
    disc = np.full(pair.disparity.shape, 128, np.uint8)
    disc[:, 40:52] = 255
    disc[pair.occluded] = 0
    cv2.imwrite(str(d / "disc.png"), disc)
    cv2.imwrite(str(d / "nonocc.png"), np.where(pair.occluded, 0, 255).astype(np.uint8))
    cv2.imwrite(str(d / "all.png"), np.full(pair.disparity.shape, 255, np.uint8))
    meta.update(mask_nonocc_official="nonocc.png", mask_all_official="all.png", mask_disc_official="disc.png")
    (d / "meta.json").write_text(json.dumps(meta))
    assert main(["stereo", "eval", str(d), "--baseline", "none", "--search", "wus", "--json"]) == 0
    (entry,) = json.loads(capsys.readouterr().out)["sets"]
    block = entry["method"]
    assert entry["masks"] == block["masks"] == "official" and "search=wus" in block["config"]
    assert 0 < block["search_fraction"] < 1
    assert 0 <= block["bad1_disc"] <= 100 and block["bad1_nonocc"] < 2.0
    assert main(["stereo", "eval", str(tmp_path)]) == 2
    assert "no meta.json" in capsys.readouterr().err
    assert main(["stereo", "eval", str(d), "--search", "wus", "--levels", "7"]) == 2
    assert "levels 7" in capsys.readouterr().err


def test_offset_reports_the_shift(tmp_path, capsys) -> None:
    from ntuhr_vision.rectify import shift_vertical

    pair, lp, rp = _write_pair(tmp_path, size=(320, 240))
    cv2.imwrite(str(rp), cv2.cvtColor(shift_vertical(pair.right, -2.0), cv2.COLOR_RGB2BGR))
    assert main(["stereo", "offset", "--left", str(lp), "--right", str(rp)]) == 0
    assert "vertical offset +2.0" in capsys.readouterr().out


def test_calibrate_needs_board_views(tmp_path, capsys) -> None:
    cv2.imwrite(str(tmp_path / "left_0.png"), np.full((60, 80), 100, np.uint8))
    cv2.imwrite(str(tmp_path / "right_0.png"), np.full((60, 80), 100, np.uint8))
    assert main(["stereo", "calibrate", str(tmp_path), "--pattern", "7x5", "--out", str(tmp_path)]) == 2
    assert "only 0 of 1 pairs" in capsys.readouterr().err
    assert main(["stereo", "calibrate", str(tmp_path), "--pattern", "7by5"]) == 2


def test_calibrate_then_disparity_of_a_raw_pair(tmp_path, capsys) -> None:
    """The user flow: calibrate from board views, then match a raw pair through the result."""
    from tests.unit.vision.test_calibration import PATTERN, SQUARE, _views

    lefts, rights = _views(10, np.random.default_rng(3))
    boards = tmp_path / "boards"
    boards.mkdir()
    for i, (a, b) in enumerate(zip(lefts, rights, strict=True)):
        cv2.imwrite(str(boards / f"left_{i}.png"), a)
        cv2.imwrite(str(boards / f"right_{i}.png"), b)
    cal = tmp_path / "cal"
    assert main(["stereo", "calibrate", str(boards), "--pattern", f"{PATTERN[0]}x{PATTERN[1]}",
                 "--square", str(SQUARE), "--out", str(cal)]) == 0
    out = capsys.readouterr().out
    assert "baseline 6" in out and (cal / "left.yaml").is_file()
    pair, lp, rp = _write_pair(tmp_path, size=(320, 240))
    assert main(["stereo", "disparity", "--left", str(lp), "--right", str(rp), "--calibration", str(cal),
                 "--max-disp", "24", "--out", str(tmp_path / "d.npy")]) == 0
    disp = np.load(tmp_path / "d.npy")  # in the rectified frame (rescaled by stereoRectify)
    assert disp.shape == (240, 320) and np.isfinite(disp).mean() > 0.9
    assert main(["stereo", "disparity", "--left", str(lp), "--right", str(rp), "--calibration",
                 str(tmp_path / "nowhere"), "--out", str(tmp_path / "e.npy")]) == 2
    assert "cannot read camera_info" in capsys.readouterr().err
