"""Residual vertical offset (Fig. 11): block matching + projected median."""

from __future__ import annotations

import numpy as np
import pytest

from ntuhr_vision.errors import ConfigError, InvalidImageError, RectificationError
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
