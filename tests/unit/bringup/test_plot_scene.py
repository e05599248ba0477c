"""``ntuhr plot BAG --scene``: the robot placed by /tf and /tf_static from its
/robot_description, with /map, /footsteps and /points, drawn from a small bag."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _transform(parent, child, T, ns):
    from geometry_msgs.msg import TransformStamped

    from ntuhr_common.geometry import matrix_to_quaternion

    t = TransformStamped()
    t.header.stamp.sec, t.header.stamp.nanosec = divmod(ns, 10**9)
    t.header.frame_id, t.child_frame_id = parent, child
    v = t.transform.translation
    v.x, v.y, v.z = (float(x) for x in T[:3, 3])
    r = t.transform.rotation
    r.x, r.y, r.z, r.w = matrix_to_quaternion(T[:3, :3])
    return t


@pytest.fixture
def scene_bag(tmp_path):
    pytest.importorskip("tf2_msgs")
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    from ntuhr_bringup.bags import BagWriter, TopicQos
    from ntuhr_bringup.conversions import (
        footsteps_to_markers,
        map_to_occupancy_grid,
        ns_to_stamp,
        points_to_cloud,
    )
    from ntuhr_common.types import Footstep, OccupancyMap
    from ntuhr_description.robot_model import load_model, pose_xyz_rpy
    from ntuhr_description.transforms import fixed_transforms, joint_transforms
    from ntuhr_description.walking import WalkingController

    model = load_model("ntuhr2")
    q = WalkingController(model).joint_vector()
    base = pose_xyz_rpy(0.4, 0.1, 0.2, 0.0, 0.0, 0.3)
    ns = 5 * 10**9
    latched = TopicQos(transient_local=True, depth=1)
    bag = tmp_path / "scene"
    grid = np.zeros((40, 40), dtype=np.int8)
    grid[10:14, 30:34] = 100  # a box ahead of the robot
    with BagWriter(bag) as w:
        w.write("/robot_description", "std_msgs/msg/String", ns, serialize_message(String(data=model.urdf_text)), latched)
        static = [_transform(a, b, T, 0) for a, b, T in fixed_transforms(model)] + [_transform("map", "odom", np.eye(4), 0)]
        w.write("/tf_static", "tf2_msgs/msg/TFMessage", ns, serialize_message(TFMessage(transforms=static)), latched)
        moving = [_transform("odom", "base_link", base, ns)] + [
            _transform(a, b, T, ns) for a, b, T in joint_transforms(model, model.joint_names, q)]
        w.write("/tf", "tf2_msgs/msg/TFMessage", ns, serialize_message(TFMessage(transforms=moving)))
        w.write("/map", "nav_msgs/msg/OccupancyGrid", ns,
                serialize_message(map_to_occupancy_grid(OccupancyMap(grid, 0.05, origin_x=-1.0, origin_y=-1.0))), latched)
        steps = footsteps_to_markers([Footstep("left", 0.5, 0.15, 0.3), Footstep("right", 0.55, 0.05, 0.3)])
        w.write("/footsteps", "visualization_msgs/msg/MarkerArray", ns, serialize_message(steps))
        rng = np.random.default_rng(0)
        near = rng.uniform([-0.05, -0.05, 0.2], [0.05, 0.05, 0.3], (100, 3))  # just in front of the head camera
        far = rng.uniform([-0.2, -0.2, 4.0], [0.2, 0.2, 5.0], (10, 3))  # beyond the drawn region
        pts = np.vstack([near, far]).astype(np.float32)
        cloud = points_to_cloud(pts, np.full((110, 3), 200, np.uint8), frame_id="left_camera_optical_frame",
                                stamp=ns_to_stamp(ns))
        w.write("/points", "sensor_msgs/msg/PointCloud2", ns + 1, serialize_message(cloud))
    return bag, model, q, base


def test_the_scene_places_every_link_by_the_transform_tree(scene_bag, tmp_path):
    from ntuhr_bringup.plot_scene import plot_scene

    bag, model, q, base = scene_bag
    out = tmp_path / "scene.png"
    scene = plot_scene(bag, out)
    assert out.stat().st_size > 10_000
    assert set(scene.links) == set(model.links)  # every link reached from map
    for link in ("l_sole", "head", "left_camera_optical_frame"):
        np.testing.assert_allclose(scene.links[link], base @ model.link_pose(q, link), atol=1e-9)
    assert scene.footsteps == 2 and scene.occupied_cells == 16
    assert scene.points == 100  # the 10 far points lie outside the drawn region
    assert scene.boxes_drawn == sum(len(lk.visuals) for lk in model.links.values())
    assert math.isclose(scene.stamp_ns * 1e-9, 5.0)


def test_the_cli_draws_the_scene_and_says_why_it_cannot(scene_bag, tmp_path):
    bag = scene_bag[0]
    cli = [sys.executable, "-m", "ntuhr_bringup.cli", "plot"]
    res = subprocess.run(cli + [str(bag), "--scene", "-o", str(tmp_path / "s.png")], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "s.png").exists() and "s.png" in res.stdout
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    from ntuhr_bringup.bags import BagWriter

    empty = tmp_path / "empty"
    with BagWriter(empty) as w:
        w.write("/odom", "nav_msgs/msg/Odometry", 1, serialize_message(Odometry()))
    res = subprocess.run(cli + [str(empty), "--scene", "-o", str(tmp_path / "e.png")], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 1 and "no /robot_description" in res.stderr
    assert res.stderr.strip().count("\n") == 0
