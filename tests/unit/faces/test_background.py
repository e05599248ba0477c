import numpy as np
import pytest

from ntuhr_faces.background import BackgroundConfig, BackgroundModel
from ntuhr_faces.errors import BadImage, TrainingError

pytestmark = pytest.mark.unit


def _static(rng, n=9, shape=(30, 40, 3)):
    base = rng.integers(40, 200, shape).astype(np.float32)
    return base, [np.clip(base + rng.normal(0, 2, shape), 0, 255).astype(np.uint8) for _ in range(n)]


def test_median_ignores_a_person_walking_through():
    rng = np.random.default_rng(0)
    base, frames = _static(rng)
    frames[3][5:15, 5:15] = 255  # one frame with an intruder
    bg = BackgroundModel.from_frames(frames)
    assert np.abs(bg.mu[..., 0] - base[..., 0]).max() < 6


def test_foreground_finds_the_new_object_only():
    rng = np.random.default_rng(1)
    base, frames = _static(rng)
    bg = BackgroundModel.from_frames(frames)
    f = np.clip(base + rng.normal(0, 2, base.shape), 0, 255).astype(np.uint8)
    f[10:20, 20:30] = np.clip(f[10:20, 20:30].astype(int) + 80, 0, 255)
    fg = bg.foreground(f)
    assert fg[10:20, 20:30].mean() > 0.95
    outside = fg.copy()
    outside[10:20, 20:30] = False
    assert outside.mean() < 0.01


def test_slow_update_absorbs_a_lighting_change_but_not_at_once():
    rng = np.random.default_rng(2)
    base, frames = _static(rng)
    bg = BackgroundModel.from_frames(frames, BackgroundConfig(alpha=0.1, k_sigma=3.0))
    brighter = np.clip(base + 25, 0, 255).astype(np.uint8)
    first = bg.foreground(brighter).mean()
    for _ in range(60):
        bg.update(brighter, foreground=np.zeros(brighter.shape[:2], bool))
    assert first > 0.5  # a sudden change is foreground
    assert bg.foreground(brighter).mean() < 0.05  # after a while it is background


def test_update_leaves_foreground_pixels_alone():
    rng = np.random.default_rng(3)
    base, frames = _static(rng)
    bg = BackgroundModel.from_frames(frames, BackgroundConfig(alpha=0.5))
    before = bg.mu.copy()
    f = frames[0].copy()
    f[:5, :5] = 255
    fg = np.zeros(f.shape[:2], bool)
    fg[:5, :5] = True
    bg.update(f, fg)
    assert np.array_equal(bg.mu[:5, :5], before[:5, :5])


def test_bad_inputs():
    with pytest.raises(TrainingError, match="at least 3 frames"):
        BackgroundModel.from_frames(np.zeros((2, 4, 4), np.uint8))
    with pytest.raises(TrainingError, match=r"\(N, H, W"):
        BackgroundModel.from_frames(np.zeros((4,), np.uint8))
    bg = BackgroundModel.from_frames(np.zeros((3, 4, 4), np.uint8))
    with pytest.raises(BadImage, match="does not match"):
        bg.foreground(np.zeros((5, 4), np.uint8))
    with pytest.raises(ValueError, match="alpha"):
        BackgroundConfig(alpha=2.0)
