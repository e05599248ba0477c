"""The exception family of :mod:`ntuhr_vision`.

Every error a core raises is a :class:`VisionError`; the nodes catch that one base class,
log the message and publish it as a ``/diagnostics`` status, and keep serving. The
subclasses that describe bad input also derive from :class:`ValueError`, so plain callers
can catch what they already expect.
"""

from __future__ import annotations

from ntuhr_common.errors import ConfigError


class VisionError(Exception):
    """Base class of every error raised by the stereo cores."""


class InvalidImageError(VisionError, ValueError):
    """An image (or image pair) has the wrong shape, dtype or size for the operation."""


class VisionConfigError(VisionError, ConfigError):
    """A stereo configuration value is out of its range (a :class:`ntuhr_common.errors.ConfigError`)."""


class CalibrationError(VisionError):
    """Calibration failed: too few views, no corners found, or a file that cannot be read."""


class RectificationError(VisionError):
    """The vertical offset between the two images could not be estimated."""


class CameraInfoError(VisionError, ValueError):
    """Camera parameters are missing or inconsistent (no focal length, no baseline...)."""


class MappingError(VisionError, ValueError):
    """Depth or pose input the mapper cannot use."""
