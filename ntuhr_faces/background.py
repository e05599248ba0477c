"""Background model: per-pixel median and Gaussian N(mu, sigma^2), updated slowly (report 4.1).

The model is learnt from a short static sequence: ``mu`` is the per-pixel median (robust to
a person walking through), ``sigma`` a robust spread (1.4826 x the median absolute deviation,
floored so that a perfectly still pixel does not flag every bit of sensor noise). A pixel is
foreground when any channel lies more than ``k_sigma`` standard deviations from ``mu``.
:meth:`BackgroundModel.update` blends new frames in with a small rate ``alpha`` at background
pixels only, so slow lighting changes are absorbed while people are not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ntuhr_faces.errors import BadImage, TrainingError


@dataclass(frozen=True)
class BackgroundConfig:
    """Parameters of the background model.

    k_sigma : foreground threshold in standard deviations.
    sigma_min : floor of sigma [intensity levels, 0..255].
    alpha : update rate per frame (0 freezes the model, 1 replaces it).
    min_frames : fewest frames accepted to build the model.
    """

    k_sigma: float = 3.0
    sigma_min: float = 4.0
    alpha: float = 0.02
    min_frames: int = 3

    def __post_init__(self) -> None:
        if not (self.k_sigma > 0):
            raise ValueError(f"k_sigma {self.k_sigma} must be positive")
        if not (self.sigma_min > 0):
            raise ValueError(f"sigma_min {self.sigma_min} must be positive")
        if not (0.0 <= self.alpha <= 1.0):
            raise ValueError(f"alpha {self.alpha} must lie in [0, 1]")
        if self.min_frames < 1:
            raise ValueError(f"min_frames {self.min_frames} must be at least 1")


class BackgroundModel:
    """Per-pixel Gaussian background, ``mu`` and ``var`` of shape (H, W, C) float32."""

    def __init__(self, mu: np.ndarray, var: np.ndarray, config: BackgroundConfig | None = None):
        self.config = config or BackgroundConfig()
        mu = np.asarray(mu, dtype=np.float32)
        var = np.asarray(var, dtype=np.float32)
        if mu.ndim == 2:
            mu, var = mu[..., None], var[..., None]
        if mu.shape != var.shape or mu.ndim != 3:
            raise ValueError(f"mu {mu.shape} and var {var.shape} must be matching (H, W[, C])")
        self.mu = mu
        self.var = np.maximum(var, np.float32(self.config.sigma_min**2))

    @classmethod
    def from_frames(
        cls, frames: np.ndarray | list[np.ndarray], config: BackgroundConfig | None = None
    ) -> BackgroundModel:
        """Build the model from a static sequence.

        Parameters
        ----------
        frames : (N, H, W) or (N, H, W, C) uint8 (or a list of equal-shaped arrays).
        """
        config = config or BackgroundConfig()
        stack = np.asarray(frames)
        if stack.ndim not in (3, 4) or stack.shape[0] == 0:
            raise TrainingError(f"background frames must be (N, H, W[, C]), got shape {stack.shape}")
        if stack.shape[0] < config.min_frames:
            raise TrainingError(
                f"background needs at least {config.min_frames} frames, got {stack.shape[0]}"
            )
        if stack.ndim == 3:
            stack = stack[..., None]
        s = stack.astype(np.float32)
        mu = np.median(s, axis=0)
        mad = np.median(np.abs(s - mu), axis=0)
        sigma = np.maximum(1.4826 * mad, config.sigma_min)
        return cls(mu, sigma**2, config)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.mu.shape

    def _check(self, frame: np.ndarray) -> np.ndarray:
        f = np.asarray(frame)
        if f.ndim == 2:
            f = f[..., None]
        if f.shape != self.mu.shape:
            raise BadImage(f"frame shape {f.shape} does not match the background {self.mu.shape}")
        return f

    def distance(self, frame: np.ndarray) -> np.ndarray:
        """(H, W) float32: the largest per-channel |frame - mu| / sigma."""
        f = self._check(frame).astype(np.float32)
        return (np.abs(f - self.mu) / np.sqrt(self.var)).max(axis=2)

    def foreground(self, frame: np.ndarray) -> np.ndarray:
        """(H, W) bool: True where the frame departs from the background by > k_sigma."""
        return self.distance(frame) > self.config.k_sigma

    def update(self, frame: np.ndarray, foreground: np.ndarray | None = None) -> None:
        """Blend ``frame`` into the model at background pixels with rate ``alpha``.

        ``foreground`` (H, W) bool, if given, marks pixels to leave untouched (by default the
        model's own foreground test is used).
        """
        f = self._check(frame).astype(np.float32)
        fg = self.foreground(frame) if foreground is None else np.asarray(foreground, bool)
        a = np.where(fg, 0.0, self.config.alpha).astype(np.float32)[..., None]
        d = f - self.mu
        self.mu += a * d
        self.var = np.maximum(
            (1 - a) * self.var + a * d * d, np.float32(self.config.sigma_min**2)
        ).astype(np.float32)
