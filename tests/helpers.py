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


class NodeHarness:
    """A node under test and an ``io`` node (the test's publishers and subscriptions) on one
    executor, in the test's own rclpy context. Subclasses build the node, then call
    ``super().__init__``; :meth:`close` shuts the executor down and destroys both nodes."""

    def __init__(self, ctx, node, io_name: str, *, threads: int = 2) -> None:
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
        from rclpy.node import Node

        self.node = node
        self.io = Node(io_name, context=ctx)
        self.ex = (MultiThreadedExecutor(num_threads=threads, context=ctx) if threads > 1
                   else SingleThreadedExecutor(context=ctx))
        self.ex.add_node(self.node)
        self.ex.add_node(self.io)

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float, what: str = "condition") -> None:
        spin_until(self.ex, predicate, timeout_s, what)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        self.io.destroy_node()


def parameter_overrides(params: dict) -> list:
    """``Node(parameter_overrides=...)`` from a {name: value} dict."""
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in params.items()]


def harness_factory(cls, ctx):
    """Generator body of a fixture that makes harnesses of ``cls(ctx, **params)`` on demand
    and closes every one of them afterwards: ``yield from harness_factory(Harness, ros_context)``."""
    made: list = []

    def make(**params):
        h = cls(ctx, **params)
        made.append(h)
        return h

    try:
        yield make
    finally:
        for h in made:
            h.close()


def assert_walkable_footsteps(steps, cs, goal, limits=None) -> None:
    """The invariants of every footstep plan: the stance pair at least, sides that alternate,
    every step within ``limits`` (default ``FootstepLimits()``; a landing sole may move
    outward by ``MAX_WIDENING_M``), every sole on free ground of the configuration space
    ``cs``, and the last pair centred on ``goal`` (x, y)."""
    import pytest

    from ntuhr_planning.footsteps import MAX_WIDENING_M, FootstepLimits, sole_points, step_metrics

    lim = limits or FootstepLimits()
    assert len(steps) >= 2
    sides = [s.side for s in steps]
    assert all(a != b for a, b in zip(sides, sides[1:], strict=False))
    m = step_metrics(steps, lim)
    assert (m[:, 0] <= lim.step_max2_m + MAX_WIDENING_M + 1e-6).all() and (m[:, 1] <= lim.turn_max2_rad + 1e-6).all()
    assert cs.points_free(sole_points(steps, lim, cs.resolution / 3), raw=True).all()
    a, b = steps[-2:]
    assert ((a.x + b.x) / 2, (a.y + b.y) / 2) == pytest.approx((goal.x, goal.y), abs=1e-6)
