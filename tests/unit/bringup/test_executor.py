"""The node runner's executor: single-threaded unless asked otherwise, a bad name refused."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

from ntuhr_bringup.runtime import EXECUTOR_VAR, executor_kind, make_executor, run_node

pytestmark = pytest.mark.unit


def test_the_default_is_the_single_threaded_executor(monkeypatch):
    monkeypatch.delenv(EXECUTOR_VAR, raising=False)
    assert executor_kind() == "single"
    monkeypatch.setenv(EXECUTOR_VAR, " Multi ")
    assert executor_kind() == "multi"
    assert executor_kind("events") == "events"  # an explicit choice wins over the environment


def test_make_executor_builds_the_kind_named(ros_context):
    for kind, cls in (("single", SingleThreadedExecutor), ("multi", MultiThreadedExecutor)):
        ex = make_executor(kind, context=ros_context)
        try:
            assert isinstance(ex, cls)
        finally:
            ex.shutdown()


def test_a_bad_executor_name_exits_2_before_anything_starts(monkeypatch, capsys):
    monkeypatch.setenv(EXECUTOR_VAR, "fast")
    with pytest.raises(ValueError, match="must be one of single, events, multi"):
        executor_kind()
    built = []
    assert run_node(lambda: built.append(1), ["x"]) == 2
    assert not built and not rclpy.ok()
    assert "executor 'fast'" in capsys.readouterr().err
