"""Skin-colour model: a CbCr Gaussian with HSV restrictions (NTUHR report, section 4.1).

A pixel's skin likelihood is the (unnormalised) bivariate Gaussian of its chrominance
(Cb, Cr) in YCbCr, ``p = exp(-0.5 d^2)`` with ``d`` the Mahalanobis distance to the learnt
mean. Chrominance alone is unreliable where colour is poorly defined, so three HSV
restrictions drop pixels outright: very low brightness (``V < v_min``: noise dominates the
chroma), very low saturation (``S < s_min``: grey, white walls) and over-bright pixels
(``V > v_max``: clipped highlights).

The Gaussian is evaluated once into a 256 x 256 (Cr, Cb) lookup table, so a 320x240 frame
costs two colour conversions and one table lookup.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ntuhr_faces.errors import BadImage, TrainingError

# A generic skin chrominance prior (Cb, Cr) and covariance, used until a model is fitted to
# face samples: values of the order published for YCbCr skin models (e.g. Hsu, Abdel-Mottaleb
# and Jain, PAMI 2002); fitted models replace them.
DEFAULT_MEAN_CBCR = (112.0, 152.0)
DEFAULT_COV_CBCR = ((90.0, -40.0), (-40.0, 110.0))


def check_colour_image(image: np.ndarray, name: str = "image") -> np.ndarray:
    """Return ``image`` if it is a non-empty (H, W, 3) uint8 BGR array, else raise BadImage."""
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3:
        raise BadImage(f"{name} must be an (H, W, 3) colour array, got shape {a.shape}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise BadImage(f"{name} is empty ({a.shape[1]}x{a.shape[0]})")
    if a.dtype != np.uint8:
        raise BadImage(f"{name} must be uint8, got {a.dtype}")
    return a


@dataclass(frozen=True)
class HsvLimits:
    """HSV restrictions on skin pixels (OpenCV scales: S, V in 0..255).

    Parameters
    ----------
    v_min : pixels darker than this are never skin (chroma is noise there).
    s_min : pixels less saturated than this are never skin (grey, white).
    v_max : pixels brighter than this are never skin (clipped highlights).
    """

    v_min: int = 40
    s_min: int = 25
    v_max: int = 250

    def __post_init__(self) -> None:
        for name in ("v_min", "s_min", "v_max"):
            v = getattr(self, name)
            if not (0 <= int(v) <= 255):
                raise ValueError(f"HSV limit {name}={v} must lie in 0..255")
        if self.v_min >= self.v_max:
            raise ValueError(f"v_min {self.v_min} must be below v_max {self.v_max}")

    def valid(self, hsv: np.ndarray) -> np.ndarray:
        """(H, W) bool: True where a pixel of the (H, W, 3) HSV image passes all three tests."""
        s = hsv[..., 1]
        v = hsv[..., 2]
        return (v >= self.v_min) & (v <= self.v_max) & (s >= self.s_min)


@dataclass(frozen=True)
class SkinModel:
    """A CbCr Gaussian skin model.

    Parameters
    ----------
    mean_cbcr : (2,) mean chrominance (Cb, Cr), 0..255.
    cov_cbcr : (2, 2) symmetric positive-definite covariance of (Cb, Cr).
    hsv : the HSV restrictions.
    n_samples : number of pixels the model was fitted on (0 for the prior).
    """

    mean_cbcr: tuple[float, float] = DEFAULT_MEAN_CBCR
    cov_cbcr: tuple[tuple[float, float], tuple[float, float]] = DEFAULT_COV_CBCR
    hsv: HsvLimits = field(default_factory=HsvLimits)
    n_samples: int = 0

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean_cbcr, dtype=float)
        cov = np.asarray(self.cov_cbcr, dtype=float)
        if mean.shape != (2,) or not np.all(np.isfinite(mean)):
            raise ValueError(f"skin mean {self.mean_cbcr} must be two finite numbers")
        if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
            raise ValueError(f"skin covariance {self.cov_cbcr} must be a finite 2x2 matrix")
        if not np.allclose(cov, cov.T) or np.linalg.eigvalsh(cov).min() <= 1e-6:
            raise ValueError(f"skin covariance {self.cov_cbcr} must be symmetric positive definite")
        object.__setattr__(self, "mean_cbcr", (float(mean[0]), float(mean[1])))
        object.__setattr__(self, "cov_cbcr", ((cov[0, 0], cov[0, 1]), (cov[1, 0], cov[1, 1])))
        object.__setattr__(self, "_lut", _gaussian_lut(mean, cov))

    @classmethod
    def fit(
        cls, pixels_bgr: np.ndarray, hsv: HsvLimits | None = None, min_samples: int = 50
    ) -> SkinModel:
        """Fit the Gaussian to skin samples.

        Parameters
        ----------
        pixels_bgr : (N, 3) or (H, W, 3) uint8 BGR skin samples (e.g. face centres).
        hsv : restrictions applied to the samples before fitting (and kept in the model).
        min_samples : fewer valid samples than this raise TrainingError.
        """
        hsv = hsv or HsvLimits()
        px = np.asarray(pixels_bgr)
        if px.dtype != np.uint8 or px.shape[-1] != 3:
            raise TrainingError(f"skin samples must be uint8 BGR (..., 3), got {px.dtype} {px.shape}")
        px = px.reshape(-1, 1, 3)
        keep = hsv.valid(cv2.cvtColor(px, cv2.COLOR_BGR2HSV)).ravel()
        ycrcb = cv2.cvtColor(px, cv2.COLOR_BGR2YCrCb).reshape(-1, 3)[keep]
        if len(ycrcb) < min_samples:
            raise TrainingError(
                f"only {len(ycrcb)} of {px.shape[0]} skin samples pass the HSV limits "
                f"(need {min_samples})"
            )
        cbcr = ycrcb[:, [2, 1]].astype(float)
        mean = cbcr.mean(axis=0)
        cov = np.cov(cbcr, rowvar=False) + np.eye(2) * 1.0  # regularise degenerate samples
        return cls(tuple(mean), tuple(map(tuple, cov)), hsv, n_samples=int(len(cbcr)))

    def merged(self, other: SkinModel, weight: float) -> SkinModel:
        """The moment-matched Gaussian of a mixture: ``weight`` of ``other``, the rest of self.

        Pooling two skin models this way (mean and covariance of the pooled samples) widens
        the model where they disagree, e.g. a model fitted to one camera's white balance
        pooled with the generic prior; with a small weight it is a slow online update.
        """
        if not (0.0 <= weight <= 1.0):
            raise ValueError(f"merge weight {weight} must lie in [0, 1]")
        m1, m2 = np.asarray(self.mean_cbcr), np.asarray(other.mean_cbcr)
        c1, c2 = np.asarray(self.cov_cbcr), np.asarray(other.cov_cbcr)
        w = float(weight)
        mean = (1 - w) * m1 + w * m2
        d = (m1 - m2)[:, None]
        cov = (1 - w) * c1 + w * c2 + w * (1 - w) * (d @ d.T)
        return SkinModel(tuple(mean), tuple(map(tuple, cov)), self.hsv, self.n_samples + other.n_samples)

    def mahalanobis(self, cbcr: tuple[float, float]) -> float:
        """Mahalanobis distance of a chrominance (Cb, Cr) from the model's mean."""
        d = np.asarray(cbcr, float) - np.asarray(self.mean_cbcr)
        return float(np.sqrt(d @ np.linalg.inv(np.asarray(self.cov_cbcr)) @ d))

    def probability(self, image_bgr: np.ndarray) -> np.ndarray:
        """Skin likelihood of every pixel.

        Parameters
        ----------
        image_bgr : (H, W, 3) uint8 BGR image.

        Returns
        -------
        (H, W) uint8 likelihood scaled to 0..255 (255 at the mean chrominance), 0 where an
        HSV restriction fails. This is the back-projection CamShift consumes.
        """
        img = check_colour_image(image_bgr)
        ycrcb = cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb)
        prob = self._lut[ycrcb[..., 1], ycrcb[..., 2]]  # type: ignore[attr-defined]
        hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
        prob[~self.hsv.valid(hsv)] = 0
        return prob

    def to_dict(self) -> dict[str, object]:
        return {
            "mean_cbcr": list(self.mean_cbcr),
            "cov_cbcr": [list(r) for r in self.cov_cbcr],
            "hsv": {"v_min": self.hsv.v_min, "s_min": self.hsv.s_min, "v_max": self.hsv.v_max},
            "n_samples": self.n_samples,
        }

    @classmethod
    def from_dict(cls, d: dict) -> SkinModel:
        cov = d["cov_cbcr"]
        return cls(
            tuple(d["mean_cbcr"]),
            (tuple(cov[0]), tuple(cov[1])),
            HsvLimits(**d["hsv"]),
            int(d.get("n_samples", 0)),
        )


def _gaussian_lut(mean_cbcr: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(256, 256) uint8 table indexed [Cr, Cb] of 255 * exp(-0.5 Mahalanobis^2)."""
    inv = np.linalg.inv(cov)
    v = np.arange(256, dtype=float)
    cr, cb = np.meshgrid(v, v, indexing="ij")
    dcb = cb - mean_cbcr[0]
    dcr = cr - mean_cbcr[1]
    d2 = inv[0, 0] * dcb * dcb + 2 * inv[0, 1] * dcb * dcr + inv[1, 1] * dcr * dcr
    return np.round(255.0 * np.exp(-0.5 * d2)).astype(np.uint8)
