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

    from ntuhr_description.feet import FootstepLimits
    from ntuhr_planning.footsteps import MAX_WIDENING_M, sole_points, step_metrics

    lim = limits or FootstepLimits()
    assert len(steps) >= 2
    sides = [s.side for s in steps]
    assert all(a != b for a, b in zip(sides, sides[1:], strict=False))
    m = step_metrics(steps, lim)
    assert (m[:, 0] <= lim.step_max2_m + MAX_WIDENING_M + 1e-6).all() and (m[:, 1] <= lim.turn_max2_rad + 1e-6).all()
    assert cs.points_free(sole_points(steps, lim, cs.resolution / 3), raw=True).all()
    a, b = steps[-2:]
    assert ((a.x + b.x) / 2, (a.y + b.y) / 2) == pytest.approx((goal.x, goal.y), abs=1e-6)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def foxglove_message(port: int, wanted: dict[str, str], topic: str, poke: Callable[[], None],
                     timeout_s: float = 20.0) -> bytes:
    """Through a Foxglove WebSocket server on ``port``: wait until it advertises every topic of
    ``wanted`` ({topic: schema name}, CDR-encoded), subscribe ``topic`` and return the CDR
    payload of its first message. ``poke()`` runs before each wait (publish the message again:
    the subscription may not be in place for the first one)."""
    import asyncio
    import json
    import struct

    import websockets

    async def client() -> bytes:
        protocols = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=protocols) as ws:
            ids: dict[str, int] = {}
            deadline = time.monotonic() + timeout_s
            while len(ids) < len(wanted) and time.monotonic() < deadline:
                frame = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if frame.get("op") == "advertise":
                    for ch in frame["channels"]:
                        if ch["topic"] in wanted:
                            assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg", ch
                            assert ch["schemaName"] == wanted[ch["topic"]], ch
                            ids[ch["topic"]] = ch["id"]
            assert set(ids) == set(wanted), ids
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": ids[topic]}]}))
            while time.monotonic() < deadline:
                poke()
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                if isinstance(frame, bytes) and frame[0] == 1 and struct.unpack_from("<I", frame, 1)[0] == 7:
                    return frame[13:]  # opcode, subscription id (u32), receive time (u64), payload
            raise AssertionError(f"no {topic} message came through the bridge")

    return asyncio.run(client())
