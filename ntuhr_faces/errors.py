"""The exception family of :mod:`ntuhr_faces`.

Every error the cores raise derives from :class:`FacesError` (itself a ``ValueError`` where
the cause is bad input), so a node can catch one type, log it and keep serving.
"""

from __future__ import annotations


class FacesError(Exception):
    """Base class of every error raised by the face cores."""


class BadImage(FacesError, ValueError):
    """An input image has the wrong shape, dtype or size (empty, not colour, ...)."""


class NotTrained(FacesError):
    """A classifier or model was used before it was fitted / enrolled."""


class TrainingError(FacesError, ValueError):
    """Training data is unusable (too few samples, a single class, mismatched labels)."""


class ModelFormatError(FacesError):
    """A model file is missing, corrupt, or of an incompatible format version."""


class NoTrainingData(FacesError, FileNotFoundError):
    """No data set was found to build the default model from."""


class GalleryError(FacesError, ValueError):
    """A gallery entry is malformed or names photos that do not exist."""
