"""Issue 15, "one message takes a node down or wedges it": each message of the issue, into
the node it broke, in process. The node refuses it with a reason, counts it, keeps what it
had, and serves the next good message."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from ntuhr_bringup.conversions import map_to_occupancy_grid
from ntuhr_common.types import OccupancyMap, Pose2D
from tests.faults import messages as m
from tests.faults.harness import assert_refused, callback, rejected
from tests.helpers import NodeHarness, parameter_overrides

pytestmark = [pytest.mark.faults, pytest.mark.node]


# ----------------------------------------------------------------------------- camera_info
def _broken_infos():
    """fx NaN, fy 0, a non-finite principal point, width 0 (the issue's four)."""
    out = []
    for index, value in ((0, math.nan), (4, 0.0), (2, math.inf), (5, math.nan)):
        msg = m.good_camera_info()
        k = list(msg.k)
        k[index] = value
        msg.k = k
        out.append(msg)
    msg = m.good_camera_info()
    msg.width = 0
    out.append(msg)
    return out


def test_mapping_node_refuses_camera_info_it_cannot_use_and_keeps_the_last_good_one(ros_context) -> None:
    from ntuhr_vision.mapping_node import MappingNode

    node = MappingNode(context=ros_context)
    try:
        on_info = callback(node, "/stereo/left/camera_info")
        on_info(m.good_camera_info(fx=300.0))
        good = node._camera
        assert good is not None and good.fx == 300.0
        for k, msg in enumerate(_broken_infos()):
            before = node.diag.counter("bad_input")
            on_info(msg)  # raised out of the callback before: the node exited
            assert node.diag.counter("bad_input") == before + 1
            assert node._camera is good, k
        assert "camera_info" in node.diag.message
    finally:
        node.destroy_node()


def test_stereo_node_refuses_camera_info_of_the_wrong_sizes(ros_context) -> None:
    from ntuhr_vision.stereo_node import StereoNode

    node = StereoNode(context=ros_context)
    try:
        on_info = callback(node, "/stereo/left/camera_info")
        for field, value in (("k", [1.0] * 4), ("p", [float("nan")] * 12), ("d", [0.0] * 40)):
            msg = m.good_camera_info()
            setattr(msg, field, value)
            before = rejected(node)
            on_info(msg)  # a 4-value K raised a reshape ValueError out of the callback before
            assert_refused(node, before, field)
            assert node._infos["left"] is None
    finally:
        node.destroy_node()


# ----------------------------------------------------------------------------- /map limits
class PlannerHarness(NodeHarness):
    def __init__(self, ctx, **params) -> None:
        from ntuhr_planning.planner_node import PlannerNode

        super().__init__(ctx, PlannerNode(context=ctx, parameter_overrides=parameter_overrides(params)),
                         "planner_limits_io", threads=1)
        self.on_map = callback(self.node, "/map")
        self.on_odom = callback(self.node, "/odom")
        self.on_goal = callback(self.node, "/goal_pose")


@pytest.mark.parametrize(("resolution", "cells"), [(1e-4, 50), (1e-5, 50), (0.05, 3000)])
def test_planner_refuses_a_map_it_cannot_afford_and_keeps_planning_on_the_old_one(
        ros_context, resolution: float, cells: int) -> None:
    """1e-4 m made a 2403-px dilation kernel that no new goal could cancel, 1e-5 m ~35 GB of
    meshgrids; 3000 x 3000 cells pass the 4M default only with the limit lowered here."""
    from visualization_msgs.msg import MarkerArray

    from ntuhr_bringup.runtime import QOS_LATCHED

    h = PlannerHarness(ros_context, max_map_cells=1_000_000)
    try:
        steps: list = []
        h.io.create_subscription(MarkerArray, "/footsteps", steps.append, QOS_LATCHED)
        h.on_map(m.good_grid(60))
        good = h.node._map
        h.on_odom(m.good_odometry(Pose2D(0.5, 1.5, 0.0)))
        big = map_to_occupancy_grid(OccupancyMap(np.zeros((cells, cells), np.int8), resolution))
        big.header.frame_id = "map"
        t0 = time.monotonic()
        h.on_map(big)
        assert time.monotonic() - t0 < 2.0  # refused from its header, nothing built
        assert h.node._map is good
        assert h.node.diag.counter("rejected_maps") == 1
        assert "limit" in h.node.diag.message and "previous map is kept" in h.node.diag.message
        h.on_goal(m.good_goal(2.5, 1.5))  # plans on the old map at once
        h.spin_until(lambda: any(len(s.markers) > 2 for s in steps), 30.0, "/footsteps on the old map")
    finally:
        h.close()


def test_a_footprint_wider_than_the_inflation_limit_is_refused(ros_context) -> None:
    h = PlannerHarness(ros_context, max_inflation_cells=10)
    try:
        h.on_map(m.good_grid(60, resolution=0.01))  # 0.12 m footprint = 12 cells
        assert h.node._map is None and "max_inflation_cells" in h.node.diag.message
        h.on_map(m.good_grid(60, resolution=0.02))  # 6 cells: fine
        assert h.node._map is not None
    finally:
        h.close()


# ----------------------------------------------------------------------------- faces
@pytest.mark.parametrize("frames", [1, 2])
def test_faces_node_refuses_to_start_with_too_few_background_frames(ros_context, frames: int) -> None:
    from ntuhr_faces.faces_node import FacesNode

    with pytest.raises(ValueError, match=f"background_frames {frames}: 0 \\(off\\) or at least 3"):
        FacesNode(context=ros_context, parameter_overrides=parameter_overrides(
            {"model_path": "none", "background_frames": frames}))


def test_faces_node_learns_the_background_again_when_the_frame_size_changes(ros_context) -> None:
    from ntuhr_faces.faces_node import FacesNode
    from ntuhr_faces.synthetic import render_blobs

    node = FacesNode(context=ros_context, parameter_overrides=parameter_overrides(
        {"model_path": "none", "publish_image": False, "background_frames": 3}))
    try:
        on_image = callback(node, "/stereo/left/image_raw")
        rng = np.random.default_rng(0)
        from ntuhr_bringup.conversions import array_to_image

        for shape in ((120, 160), (120, 160), (60, 80), (60, 80), (60, 80)):
            on_image(array_to_image(render_blobs(shape, [], rng), "bgr8", frame_id="f"))
        assert node._pipeline.background is not None and node._pipeline.background.shape[:2] == (60, 80)
        assert node.diag.counter("bad_frames") == 0
    finally:
        node.shutdown()
        node.destroy_node()


# ----------------------------------------------------------------------------- sim caps
@pytest.mark.slow
def test_sim_refuses_footsteps_and_trajectories_longer_than_its_limits(ros_context) -> None:
    from ntuhr_description.sim_node import SimNode

    node = SimNode(context=ros_context, parameter_overrides=parameter_overrides(
        {"real_time": False, "camera_rate_hz": 0.0}))
    try:
        on_steps, on_cmd = callback(node, "/footsteps"), callback(node, "/joint_commands")
        steps = [m.footstep_marker(i, "left" if i % 2 else "right", 0.0, 0.0) for i in range(5000)]
        from visualization_msgs.msg import Marker, MarkerArray

        too_many_steps = MarkerArray(markers=[Marker(action=Marker.DELETEALL), *steps])
        too_long = m.trajectory(["neck_yaw"], [[0.0]] * 5000, dt_s=0.01)
        # the node's own work, in CPU time of this thread: building 5000-element messages is the
        # sender's, and the unpaced physics thread holding the GIL is waiting, not work
        t0 = time.thread_time()
        on_steps(too_many_steps)
        assert "5001 footstep markers exceed the limit of 1001" in node.diag.message
        on_cmd(too_long)
        assert "5000 trajectory points exceed the limit of 1000" in node.diag.message
        assert time.thread_time() - t0 < 0.5
        assert node.diag.counter("rejected") == 2
        on_cmd(m.trajectory(["neck_yaw"], [[0.1]]))
        assert "/joint_commands accepted" in node.diag.message
    finally:
        node.destroy_node()
