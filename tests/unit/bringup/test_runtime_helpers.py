"""runtime's helpers without a node: the latest-only worker and the parameters-to-config builder."""

from __future__ import annotations

import threading
from dataclasses import dataclass

import pytest

from ntuhr_bringup.runtime import LatestWorker, config_from_parameters
from tests.helpers import wait_for

pytestmark = pytest.mark.unit


def _worker(done: list, gate: threading.Event, **kwargs) -> LatestWorker:
    def work(job):
        gate.wait(5.0)
        if job == "boom":
            raise RuntimeError("boom")
        done.append(job)

    return LatestWorker(work, name="test-worker", **kwargs)


def _until(predicate, timeout_s: float = 5.0) -> None:
    wait_for(predicate, timeout_s, poll_s=0.001)


def test_only_the_newest_waiting_job_runs_and_the_replaced_ones_are_counted():
    done: list = []
    gate = threading.Event()
    started = []
    w = _worker(done, gate, on_start=lambda: started.append(len(done)))
    try:
        assert w.submit(0) is False
        _until(lambda: w._job is None)  # noqa: SLF001 - the worker holds job 0, waiting on the gate
        assert [w.submit(i) for i in (1, 2, 3)] == [False, True, True]
        gate.set()
        _until(lambda: len(done) == 2)
    finally:
        w.close()
    assert started == [0]  # the warm-up ran first, once
    assert done == [0, 3] and w.replaced == 2


def test_close_lets_the_running_job_finish_and_drops_the_waiting_one():
    done: list = []
    gate = threading.Event()
    w = _worker(done, gate)
    w.submit(0)
    _until(lambda: w._job is None)  # noqa: SLF001
    w.submit(1)
    w.close(timeout_s=0.0)
    gate.set()
    w._thread.join(5.0)  # noqa: SLF001
    assert done == [0] and not w._thread.is_alive()  # noqa: SLF001
    assert w.submit(2) is False and w.closed


def test_a_failing_job_goes_to_on_error_and_the_worker_goes_on():
    done: list = []
    errors: list = []
    gate = threading.Event()
    gate.set()
    w = _worker(done, gate, on_error=errors.append)
    try:
        w.submit("boom")
        _until(lambda: errors)
        w.submit("after")
        _until(lambda: done)
    finally:
        w.close()
    assert [str(e) for e in errors] == ["boom"] and done == ["after"]


@dataclass(frozen=True)
class _Config:
    rate_hz: float = 10.0
    count: int = 3
    name: str = "a"
    enabled: bool = True
    gain: float = 1  # a float field with an integer default

    def __post_init__(self) -> None:
        if self.rate_hz <= 0:
            raise ValueError(f"rate_hz {self.rate_hz} must be positive")


def test_config_from_parameters_casts_renames_and_lets_the_config_check():
    values = {"rate_hz": 5, "count": 7, "label": "b", "enabled": 0, "other": 1, "gain": 0.5}
    cfg = config_from_parameters(_Config, values, ("rate_hz", "count", "enabled", "gain"), renamed={"name": "label"})
    assert cfg == _Config(rate_hz=5.0, count=7, name="b", enabled=False, gain=0.5)
    assert type(cfg.rate_hz) is float  # a ROS integer in a float field
    assert config_from_parameters(_Config, values, (), count=1) == _Config(count=1)
    with pytest.raises(TypeError, match="_Config has no field other"):
        config_from_parameters(_Config, values, ("other",))
    with pytest.raises(ValueError, match="rate_hz -1.0 must be positive"):
        config_from_parameters(_Config, {"rate_hz": -1}, ("rate_hz",))
