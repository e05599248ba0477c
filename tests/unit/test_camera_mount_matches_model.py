"""Mapping and the robot agree on where the left camera is: the mapper's default mount is the
URDF's left_camera_link in base_link at the standing neck pitch, and composing it with the
simulation's base pose (what /odom carries) gives the simulated camera's pose while walking."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntuhr_common.types import Footstep
from ntuhr_description.robot_model import load_model
from ntuhr_vision.mapping import CameraMount

pytestmark = pytest.mark.unit

_LINK_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _node_mount() -> CameraMount:
    from ntuhr_vision.mapping_node import PARAMETERS

    return CameraMount(tuple(PARAMETERS["camera_xyz_m"][0]), tuple(PARAMETERS["camera_rpy_rad"][0]))


def test_the_default_mount_is_the_urdf_camera_at_the_standing_neck_pitch() -> None:
    model = load_model()
    T = model.link_pose(model.standing_posture(), "left_camera_link")
    for mount in (CameraMount(), _node_mount()):
        rot, pos = mount.optical_in_map(np.eye(4))
        assert pos == pytest.approx(T[:3, 3], abs=2e-4)
        assert np.allclose(rot, T[:3, :3] @ _LINK_FROM_OPTICAL, atol=1e-4)


def test_odometry_and_the_mount_give_the_simulated_camera_while_walking() -> None:
    from ntuhr_description.sim import Simulation
    from ntuhr_description.walker import SimWalker
    from ntuhr_description.walking import WalkingController

    mount = CameraMount()
    with Simulation() as sim:
        ctrl = WalkingController(sim.model)
        walker = SimWalker(sim, ctrl)
        steps = [Footstep("left" if i % 2 else "right", 0.05 * i, 0.04 if i % 2 else -0.04, 0.0)
                 for i in range(1, 7)]
        plan = ctrl.walk(steps)
        worst_pos, worst_dir = 0.0, 0.0
        while ctrl.tick < plan.end_tick:
            walker.tick()
            if ctrl.tick % 25:
                continue
            rot, pos = mount.optical_in_map(sim.base_pose())
            cam = sim.camera_poses()[0]
            worst_pos = max(worst_pos, float(np.linalg.norm(pos - cam[:3, 3])))
            worst_dir = max(worst_dir, math.degrees(math.acos(min(1.0, float(rot[:, 2] @ cam[:3, 0])))))
    assert worst_pos < 1e-3 and worst_dir < 0.05  # the neck holds still: the mount is exact
