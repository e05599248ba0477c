"""Residual vertical offset (Fig. 11): block matching + projected median."""

from __future__ import annotations

import numpy as np
import pytest

from ntuhr_common.errors import ConfigError
from ntuhr_vision.errors import InvalidImageError, RectificationError
from ntuhr_vision.rectify import OffsetConfig, estimate_vertical_offset, shift_vertical
from ntuhr_vision.synthetic import step_pair

pytestmark = pytest.mark.unit


@pytest.mark.parametrize("offset", [0.0, 1.5, -2.25, 4.0])
def test_recovers_a_known_vertical_offset(offset: float) -> None:
    pair = step_pair(10.0, 24.0, rng=np.random.default_rng(7))
    right = shift_vertical(pair.right, -offset)  # right row = left row + offset
    est = estimate_vertical_offset(pair.left, right, OffsetConfig(max_disparity_px=32))
    assert est.offset_px == pytest.approx(offset, abs=0.2)
    assert est.blocks >= 20
    fixed = shift_vertical(right, est.offset_px)
    again = estimate_vertical_offset(pair.left, fixed, OffsetConfig(max_disparity_px=32))
    assert abs(again.offset_px) < 0.2


def test_median_ignores_a_minority_of_wrong_blocks() -> None:
    pair = step_pair(10.0, 24.0, rng=np.random.default_rng(8))
    right = shift_vertical(pair.right, -2.0)
    right[:, :60] = np.roll(right[:, :60], 6, axis=0)  # a band that votes for the wrong offset
    est = estimate_vertical_offset(pair.left, right, OffsetConfig(max_disparity_px=32))
    assert est.offset_px == pytest.approx(2.0, abs=0.3)


def test_errors() -> None:
    flat = np.full((120, 160), 90, np.uint8)
    with pytest.raises(RectificationError, match="textured blocks"):
        estimate_vertical_offset(flat, flat)
    with pytest.raises(InvalidImageError, match="differ in size"):
        estimate_vertical_offset(flat, flat[:100])
    with pytest.raises(ConfigError, match="max_offset_px"):
        OffsetConfig(max_offset_px=0)


def test_ambiguous_blocks_are_rejected_before_they_vote() -> None:
    # rows repeat every 5 px over two thirds of the image: there each block matches at
    # offset - 5, offset and offset + 5 alike, and the first of those is the argmin
    rng = np.random.default_rng(3)
    h, w = 144, 192
    left = rng.integers(0, 255, (h, w)).astype(np.uint8)
    period = rng.integers(0, 255, (5, w)).astype(np.uint8)
    left[:, 64:] = np.tile(period, (h // 5 + 1, 1))[:h, 64:]
    right = shift_vertical(left, -2.0)  # right row = left row + 2
    kept = estimate_vertical_offset(left, right, OffsetConfig(max_disparity_px=0))
    assert kept.offset_px == pytest.approx(2.0, abs=0.2)
    assert kept.spread_px < 0.2  # only the unique blocks voted
    naive = estimate_vertical_offset(left, right, OffsetConfig(max_disparity_px=0, ambiguity_ratio=1.0))
    assert abs(naive.offset_px - 2.0) > 2.0  # without the check the repeated rows carry the median
    assert naive.blocks > kept.blocks
    with pytest.raises(ConfigError, match="ambiguity_ratio"):
        OffsetConfig(ambiguity_ratio=0.0)
