"""Bringup reads the planner's /planner/status JSON, not its log lines."""

from __future__ import annotations

import json

import pytest

from ntuhr_bringup.bringup import PlannerStatus, parse_planner_status
from ntuhr_planning.replan import ReplanState


def test_reads_what_the_planner_publishes() -> None:
    from ntuhr_common.types import Pose2D

    s = ReplanState()
    s.goal(Pose2D(1.0, -0.5, 0.25))
    text = json.dumps({**s.status(), "frame": "map"})
    assert parse_planner_status(text) == PlannerStatus(goal=(1.0, -0.5, 0.25), reached=None, frame="map")
    s.map_changed()
    s.odom(Pose2D(0.0, 0.0, 0.0), 0.0, 0.0)
    job = s.take()
    s.review(job, lambda _p: True)
    s.planned(job, [[0.0, 0.0, 0.0], [1.0, -0.5, 0.25]], None, "new goal")
    s.odom(Pose2D(1.0, -0.5, 0.0), 0.0, 0.0)
    assert parse_planner_status(json.dumps({**s.status(), "frame": "world"})) == PlannerStatus(
        goal=None, reached=(1.0, -0.5, 0.25), frame="world")


@pytest.mark.parametrize(
    "text",
    ["", "not json", "[1, 2]", '{"goal": [1, 2]}', '{"goal": [1, 2, "x"]}', '{"goal": [1, NaN, 0]}',
     '{"goal": [true, 0, 0]}'],
)
def test_a_malformed_status_names_no_goal(text: str) -> None:
    status = parse_planner_status(text)
    assert status is None or status.goal is None
