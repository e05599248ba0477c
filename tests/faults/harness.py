"""Feeding a node's subscription callbacks directly (the executor's own call, without DDS),
and the checks every fault test makes on the node's /diagnostics afterwards."""

from __future__ import annotations

from collections.abc import Callable


def callback(node, topic: str) -> Callable:
    """The (guarded) callback the node registered for ``topic``."""
    subs = [s for s in node.subscriptions if s.topic_name == topic]
    assert subs, f"{node.get_name()} does not subscribe {topic}"
    return subs[0].callback


def rejected(node) -> int:
    return node.diag.counter("rejected_messages")


def assert_refused(node, before: int, what: str = "") -> None:
    """The node counted one more rejected message, refused by its own checks: the last
    reason is not the guard's catch-all for an exception nobody expected."""
    assert rejected(node) > before, f"{what}: not counted as rejected"
    reason = node.diag.value("last_rejected") or ""
    assert "internal error" not in reason, f"{what}: {reason}"


def assert_no_internal_error(node) -> None:
    reason = node.diag.value("last_rejected") or ""
    assert "internal error" not in reason, reason
