"""The shared input checks (ntuhr_bringup/validate.py): one refusal per bad field."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_bringup.conversions import MessageError, array_to_image
from ntuhr_bringup.validate import (
    InputGuard,
    TimeJump,
    camera_intrinsics,
    check_count,
    check_grid,
    check_image,
    declared_parameters,
    descriptor_range,
)
from tests.faults.messages import good_camera_info, good_grid

pytestmark = pytest.mark.unit


def _image(**fields):
    msg = array_to_image(np.zeros((4, 6, 3), np.uint8), "rgb8")
    for k, v in fields.items():
        setattr(msg, k, v)
    return msg


def test_a_good_image_passes() -> None:
    assert check_image(_image(), max_pixels=24) == (4, 6)


@pytest.mark.parametrize(("fields", "limit", "match"), [
    ({"encoding": "yuv422"}, 100, "encoding 'yuv422' is not one of"),
    ({"width": 0}, 100, r"empty \(0x4\)"),
    ({"width": 6, "height": 2**31}, 100, "exceeds the limit of 100 pixels"),
    ({}, 23, "exceeds the limit of 23 pixels"),
    ({"step": 17}, 100, "step 17 does not fit"),
    ({"step": 10**6}, 100, "step 1000000 does not fit"),
    ({"data": bytes(10)}, 100, "data has 10 bytes, expected step\\*height = 18\\*4"),
])
def test_bad_images_are_refused(fields, limit: int, match: str) -> None:
    with pytest.raises(MessageError, match=match):
        check_image(_image(**fields), max_pixels=limit)


def test_camera_intrinsics_of_a_good_camera_info() -> None:
    c = camera_intrinsics(good_camera_info(width=320, height=240, fx=277.0), max_pixels=10**6)
    assert (c.fx, c.fy, c.width, c.height) == (277.0, 277.0, 320, 240)


@pytest.mark.parametrize(("index", "value", "match"), [
    (0, math.nan, "K .* is not finite"),
    (4, 0.0, "focal lengths fx 277.13, fy 0.0 must be positive"),
    (0, -1.0, "must be positive"),
    (2, math.inf, "not finite"),
    (5, 1e9, "principal point"),
])
def test_camera_info_with_a_bad_k_is_refused(index: int, value: float, match: str) -> None:
    msg = good_camera_info()
    k = list(msg.k)
    k[index] = value
    msg.k = k
    with pytest.raises(MessageError, match=match):
        camera_intrinsics(msg, max_pixels=10**6)


@pytest.mark.parametrize(("field", "value", "match"), [
    ("width", 0, "size 0x240 is empty"),
    ("height", 100_000, "exceeds the limit"),
    ("k", [0.0] * 9, "uncalibrated"),
    ("k", [1.0] * 8, "K has 8 values, expected 9"),
    ("p", [math.nan] * 12, "P .* is not finite"),
    ("d", [0.0] * 17, "at most 16"),
])
def test_camera_info_with_a_bad_field_is_refused(field: str, value, match: str) -> None:
    msg = good_camera_info()
    setattr(msg, field, value)
    with pytest.raises(MessageError, match=match):
        camera_intrinsics(msg, max_pixels=10**6)


def test_grid_limits() -> None:
    check_grid(good_grid(10), max_cells=100, min_resolution_m=0.01)
    with pytest.raises(MessageError, match="100 cells, more than the limit of 99"):
        check_grid(good_grid(10), max_cells=99, min_resolution_m=0.01)
    with pytest.raises(MessageError, match="resolution 0.05 m is below the limit of 0.1 m"):
        check_grid(good_grid(10, resolution=0.05), max_cells=100, min_resolution_m=0.1)
    msg = good_grid(10)
    msg.info.origin.position.x = math.nan
    with pytest.raises(MessageError, match="origin"):
        check_grid(msg, max_cells=100, min_resolution_m=0.01)


def test_count_limit() -> None:
    check_count(3, 3, "steps")
    with pytest.raises(MessageError, match="4 steps exceed the limit of 3"):
        check_count(4, 3, "steps")


def test_time_jump_needs_more_than_the_tolerance_back() -> None:
    t = TimeJump(1.0)
    assert not any(t.update(ns) for ns in (5_000_000_000, 6_000_000_000, 5_500_000_000))  # a late one
    assert t.update(1_000_000_000) and t.jumps == 1  # a new time line ...
    assert not t.update(1_100_000_000)  # ... followed from there
    with pytest.raises(ValueError, match="tolerance nan"):
        TimeJump(math.nan)


class _Diag:
    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.status: tuple = ()

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    def counter(self, key: str) -> int:
        return self.counts.get(key, 0)

    def set(self, level: str, message: str, **values) -> None:
        self.status = (level, message, values)


class _Node:
    def get_logger(self):
        return self

    def warn(self, text: str, **_) -> None:
        self.logged = text


def test_the_guard_turns_exceptions_into_counted_refusals() -> None:
    diag = _Diag()
    guard = InputGuard(_Node(), diag)

    def callback(msg) -> None:
        if msg == "bad":
            raise MessageError("width 0")
        if msg == "bug":
            raise KeyError("boom")

    run = guard.guarded("/topic", callback, counter="bad_input")
    run("good")
    assert guard.rejected == 0
    run("bad")
    assert diag.status == ("warn", "/topic rejected: width 0", {"last_rejected": "/topic rejected: width 0"})
    run("bug")
    assert diag.status[0] == "error" and "internal error KeyError" in diag.status[1]
    assert diag.counts == {"rejected_messages": 2, "bad_input": 2}


def test_declared_parameters_are_read_without_starting_the_node() -> None:
    planner = declared_parameters("ntuhr_planning.planner_node")
    assert descriptor_range(planner["time_limit_s"][1]) == (0.01, 120.0)
    sim = declared_parameters("ntuhr_description.sim_node")  # declares in code
    assert descriptor_range(sim["step_period_s"][1]) == (0.25, 2.0)
    assert descriptor_range(sim["map_file"][1]) is None
