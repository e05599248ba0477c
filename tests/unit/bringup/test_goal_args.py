"""``ntuhr goal --wait-for``: which of the named nodes still miss."""

from __future__ import annotations

import argparse

import pytest

from ntuhr_bringup.goal_cli import missing_subscribers, register

pytestmark = pytest.mark.unit


def _goal_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    return parser.parse_args(["goal", *argv])


def test_wait_for_takes_several_nodes_and_defaults_to_the_planner() -> None:
    assert _goal_args("1", "2").wait_for == ["ntuhr_planner"]
    args = _goal_args("1", "2", "0.5", "--wait-for", "ntuhr_planner", "ntuhr_bag_recorder", "--timeout", "3")
    assert args.wait_for == ["ntuhr_planner", "ntuhr_bag_recorder"]
    assert (args.x, args.y, args.yaw, args.timeout) == (1.0, 2.0, 0.5, 3.0)


def test_missing_subscribers_names_every_absent_node_in_order() -> None:
    subs = [("ntuhr_planner", "/"), ("ntuhr_sim", "/robot")]
    wanted = ["ntuhr_bag_recorder", "ntuhr_planner", "ntuhr_faces"]
    assert missing_subscribers(wanted, subs) == ["ntuhr_bag_recorder", "ntuhr_faces"]
    assert missing_subscribers(["ntuhr_planner", "/robot/ntuhr_sim", "ntuhr_sim"], subs) == []
    assert missing_subscribers(["/ntuhr_sim"], subs) == ["/ntuhr_sim"]  # the wrong namespace
    assert missing_subscribers([], []) == []
