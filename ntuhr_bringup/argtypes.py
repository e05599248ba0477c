"""Argument types shared by every ``ntuhr`` subcommand (``add_argument(type=...)``).

Each one turns the text into a value or raises ``argparse.ArgumentTypeError`` naming what was
wrong, so that bad input ends as one line and exit code 2 before any work starts: no
``--timeout nan`` that waits forever, no ``--seed -1`` that fails deep inside numpy.
"""

from __future__ import annotations

import argparse
import math

#: the largest seed accepted (numpy takes any non-negative integer; this keeps it printable)
MAX_SEED = 2**64 - 1


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def _integer(text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def finite_float(text: str) -> float:
    v = _number(text)
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text} must be a finite number")
    return v


def positive_float(text: str) -> float:
    v = _number(text)
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text} must be a positive number")
    return v


def non_negative_float(text: str) -> float:
    v = _number(text)
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"{text} must be a number >= 0")
    return v


def positive_int(text: str) -> int:
    v = _integer(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"{text} must be a positive integer")
    return v


def non_negative_int(text: str) -> int:
    v = _integer(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text} must be an integer >= 0")
    return v


def seed(text: str) -> int:
    """A random seed: an integer in 0 .. 2**64 - 1."""
    v = _integer(text)
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"seed {text} must be an integer in 0..2**64-1")
    return v


def port(text: str) -> int:
    v = _integer(text)
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"port {text} must lie in 1..65535")
    return v
