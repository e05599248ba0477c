"""The errors every package shares: a bad configuration value, a map file that cannot be read.

A package's own exception family keeps its base class (``VisionError``, ...) and adds the
config case by deriving from both, so ``except VisionError`` and ``except ConfigError``
both catch it. :class:`ConfigError` is a :class:`ValueError`: plain callers that expect a
bad value to raise one keep working.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration value (a file key, a parameter, a dataclass field) is out of its range.

    The message names the offending key and value.
    """


class MapError(ValueError):
    """A map file that cannot be read or makes no sense (bad header, size, thresholds)."""
