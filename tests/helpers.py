"""Bounded waits for tests: nothing here sleeps a fixed time for discovery."""

from __future__ import annotations

import time
from collections.abc import Callable


def spin_until(executor, predicate: Callable[[], bool], timeout_s: float, what: str = "condition") -> None:
    """Spin ``executor`` (or a node's executor) until ``predicate()``; fail after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.1f} s waiting for {what}")
        executor.spin_once(timeout_sec=0.05)


def wait_for(predicate: Callable[[], bool], timeout_s: float, what: str = "condition", poll_s: float = 0.05) -> None:
    """Poll ``predicate()`` without spinning (the thing spins elsewhere)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:.1f} s waiting for {what}")
        time.sleep(poll_s)
