"""How fast a node really serves, measured where it counts: the rate meter every node shares.

A node that cannot keep its rate says so on ``/diagnostics`` with the rate it reaches
(stereo: pairs matched vs pairs arriving; faces: frames tracked vs frames arriving; mapping:
depth frames integrated vs arriving; the simulation: camera pairs published vs its
``camera_rate_hz``). No rclpy here: times are plain seconds of whatever clock the node
counts in (the stamps of its messages, i.e. simulated time under ``use_sim_time``).

``RateMeter`` counts events over a sliding window. ``RateCheck`` compares the rate of the
work done with the rate expected (a fixed target, or the rate of the input), and gives the
key/values and, when it falls short, the sentence for the node's status::

    check = RateCheck("depth", target_hz=None)   # expected: the rate pairs arrive at
    check.arrived(t)                              # each input
    check.done(t)                                 # each output
    report = check.report(now)
    diag.set("ok" if report.ok else "warn", report.text if not report.ok else ..., **report.values)
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

__all__ = ["RateCheck", "RateMeter", "RateReport"]


class RateMeter:
    """Events per second over the last ``window_s`` seconds of a clock (thread-safe).

    Once the meter has run for a whole window the rate is the events in it over its length,
    so a stall lowers the rate as it lasts; before that, (events - 1) over the time since the
    first one. Time that runs backwards (a simulation reset) restarts the meter.
    """

    def __init__(self, window_s: float = 5.0) -> None:
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"rate window {window_s} s must be positive")
        self.window_s = float(window_s)
        self._times: deque[float] = deque()
        self._start: float | None = None
        self._lock = threading.Lock()
        self.total = 0

    def tick(self, t_s: float) -> None:
        """One event at ``t_s`` [s]."""
        with self._lock:
            if self._times and t_s < self._times[-1]:
                self._times.clear()
                self._start = None
            if self._start is None:
                self._start = float(t_s)
            self._times.append(float(t_s))
            self.total += 1
            self._trim(t_s)

    def _trim(self, now_s: float) -> None:
        while self._times and self._times[0] <= now_s - self.window_s:
            self._times.popleft()

    def running_s(self, now_s: float) -> float:
        """Seconds since the first event (0 before any)."""
        with self._lock:
            return 0.0 if self._start is None else max(0.0, now_s - self._start)

    def rate_hz(self, now_s: float | None = None) -> float | None:
        """The rate [Hz] over the window ending at ``now_s`` (default: the last event);
        None while fewer than two events lie in the window."""
        with self._lock:
            if self._start is None:
                return None
            last = self._times[-1] if self._times else self._start
            now = last if now_s is None or now_s < last else float(now_s)
            self._trim(now)
            n = len(self._times)
            elapsed = now - self._start
            if elapsed >= self.window_s:
                return n / self.window_s
            return (n - 1) / elapsed if n >= 2 and elapsed > 0 else None


@dataclass(frozen=True)
class RateReport:
    """What a :class:`RateCheck` found: ``ok`` (keeping up, or not measurable yet), the rate
    reached and expected [Hz] (None: not measured yet), the sentence and the key/values."""

    name: str
    ok: bool
    rate_hz: float | None
    expected_hz: float | None

    @property
    def text(self) -> str:
        if self.rate_hz is None or self.expected_hz is None:
            return f"{self.name}: rate not measured yet"
        return (f"{self.name} at {self.rate_hz:.1f} Hz of {self.expected_hz:.1f} Hz"
                + ("" if self.ok else ": cannot keep the rate"))

    @property
    def values(self) -> dict[str, str]:
        fmt = lambda v: "" if v is None else f"{v:.2f}"  # noqa: E731
        return {f"{self.name}_rate_hz": fmt(self.rate_hz), f"{self.name}_expected_hz": fmt(self.expected_hz)}


class RateCheck:
    """Work done against the rate it should reach.

    ``target_hz``: a fixed rate (the simulation's camera rate); None: the rate at which
    :meth:`arrived` is called (a node that must serve every input). The node keeps its rate
    when it reaches at least ``min_fraction`` of the expected one.
    """

    def __init__(self, name: str, *, target_hz: float | None = None, window_s: float = 5.0,
                 min_fraction: float = 0.9) -> None:
        if target_hz is not None and not (math.isfinite(target_hz) and target_hz > 0):
            raise ValueError(f"target rate {target_hz} Hz must be positive")
        if not (0 < min_fraction <= 1):
            raise ValueError(f"min_fraction {min_fraction} must lie in (0, 1]")
        self.name = name
        self.target_hz = target_hz
        self.min_fraction = float(min_fraction)
        self.inputs = RateMeter(window_s)
        self.outputs = RateMeter(window_s)

    def arrived(self, t_s: float) -> None:
        self.inputs.tick(t_s)

    def done(self, t_s: float) -> None:
        self.outputs.tick(t_s)

    def report(self, now_s: float | None = None) -> RateReport:
        expected = self.target_hz if self.target_hz is not None else self.inputs.rate_hz(now_s)
        rate = self.outputs.rate_hz(now_s)
        if expected is None:
            return RateReport(self.name, True, rate, None)
        if rate is None:
            # inputs arrive for a whole window and nothing at all comes out
            starved = now_s is not None and self.inputs.running_s(now_s) >= self.inputs.window_s
            return RateReport(self.name, not starved, 0.0 if starved else None, expected)
        return RateReport(self.name, rate >= self.min_fraction * expected, rate, expected)
