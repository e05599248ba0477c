"""``ntuhr plot BAG`` draws what the bag holds."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.unit


def _bag(path):
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message
    from stereo_msgs.msg import DisparityImage

    from ntuhr_bringup.bags import BagWriter, TopicQos
    from ntuhr_bringup.conversions import (
        array_to_image,
        faces_to_markers,
        footsteps_to_markers,
        map_to_occupancy_grid,
        poses_to_path,
    )
    from ntuhr_common.types import FaceObservation, Footstep, OccupancyMap, Pose2D

    grid = np.zeros((40, 60), np.int8)
    grid[10:30, 28:32] = 100
    grid[:, :3] = -1
    rng = np.random.default_rng(0)
    with BagWriter(path) as w:
        t = 10**18
        w.write("/map", "nav_msgs/msg/OccupancyGrid", t, serialize_message(map_to_occupancy_grid(OccupancyMap(grid, 0.05))), TopicQos(transient_local=True, depth=1))
        poses = [Pose2D(0.3 + 0.05 * i, 1.0 + 0.3 * np.sin(i / 8), 0.0) for i in range(40)]
        w.write("/plan", "nav_msgs/msg/Path", t + 1, serialize_message(poses_to_path(poses, "map")))
        steps = [Footstep("left" if i % 2 else "right", p.x, p.y + (0.04 if i % 2 else -0.04), 0.0) for i, p in enumerate(poses[::4])]
        w.write("/footsteps", "visualization_msgs/msg/MarkerArray", t + 2, serialize_message(footsteps_to_markers(steps)))
        for k in range(5):
            od = Odometry()
            od.pose.pose.position.x = 0.3 + 0.1 * k
            od.pose.pose.position.y = 1.0
            w.write("/odom", "nav_msgs/msg/Odometry", t + 10 + k, serialize_message(od))
            img = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
            w.write("/stereo/left/image_raw", "sensor_msgs/msg/Image", t + 10 + k, serialize_message(array_to_image(img, "rgb8")))
            depth = np.full((240, 320), 1.2, np.float32)
            depth[:20] = np.nan
            w.write("/depth", "sensor_msgs/msg/Image", t + 11 + k, serialize_message(array_to_image(depth, "32FC1")))
            d = DisparityImage(min_disparity=0.0, max_disparity=64.0, f=277.0, t=0.06)
            d.image = array_to_image(np.full((240, 320), 14.0, np.float32), "32FC1")
            w.write("/disparity", "stereo_msgs/msg/DisparityImage", t + 11 + k, serialize_message(d))
            faces = [FaceObservation(1, (40 + 5 * k, 50, 30, 36), "alice", 0.9, "front")]
            w.write("/faces", "visualization_msgs/msg/MarkerArray", t + 12 + k, serialize_message(faces_to_markers(faces, frame_id="left_camera_optical_frame")))


def test_plot_writes_three_pictures(tmp_path):
    bag = tmp_path / "run"
    _bag(bag)
    out = tmp_path / "pics"
    res = subprocess.run([sys.executable, "-m", "ntuhr_bringup.cli", "plot", str(bag), "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["disparity_depth.png", "face_tracks.png", "map_plan.png"]
    import matplotlib.image as mpimg

    img = mpimg.imread(out / "map_plan.png")[:, :, :3]
    blue = (img[:, :, 2] > img[:, :, 0] + 0.3) & (img[:, :, 2] > 0.6)  # left soles drawn
    assert blue.sum() > 50
    assert res.stdout.strip().splitlines()[0].endswith(".png")


def test_plot_of_a_bag_without_those_topics_exits_1(tmp_path):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from ntuhr_bringup.bags import BagWriter

    bag = tmp_path / "other"
    with BagWriter(bag) as w:
        w.write("/chatter", "std_msgs/msg/String", 1, serialize_message(String(data="hi")))
    res = subprocess.run([sys.executable, "-m", "ntuhr_bringup.cli", "plot", str(bag)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and "nothing to draw" in res.stderr
    res = subprocess.run([sys.executable, "-m", "ntuhr_bringup.cli", "plot", str(tmp_path / "nope")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "does not exist" in res.stderr


S = 100 * 10**9  # a stamp [ns]
MS = 10**6
COLOURS = [(200, 20, 60), (30, 60, 220), (240, 150, 10), (90, 230, 200)]  # left image k: one colour each


def _stamped_bag(path, left_stamps, depth_stamps, disparity_stamps, then=None):
    """Messages written in the order given (the receive order); stamps S + 100 ms * k;
    ``then(writer, t)`` writes more after them."""
    from rclpy.serialization import serialize_message
    from stereo_msgs.msg import DisparityImage

    from ntuhr_bringup.bags import BagWriter
    from ntuhr_bringup.conversions import array_to_image, ns_to_stamp

    t = 10**18
    with BagWriter(path) as w:
        for k in left_stamps:
            t += 7 * MS
            img = np.empty((60, 80, 3), np.uint8)
            img[:] = COLOURS[k]
            w.write("/stereo/left/image_raw", "sensor_msgs/msg/Image", t,
                    serialize_message(array_to_image(img, "rgb8", stamp=ns_to_stamp(S + 100 * MS * k))))
        for k in depth_stamps:
            t += 7 * MS
            depth = np.full((60, 80), 1.0 + k, np.float32)
            w.write("/depth", "sensor_msgs/msg/Image", t,
                    serialize_message(array_to_image(depth, "32FC1", stamp=ns_to_stamp(S + 100 * MS * k))))
        for k in disparity_stamps:
            t += 7 * MS
            d = DisparityImage(min_disparity=0.0, max_disparity=64.0, f=277.0, t=0.06)
            d.header.stamp = ns_to_stamp(S + 100 * MS * k)
            d.image = array_to_image(np.full((60, 80), 10.0 + k, np.float32), "32FC1", stamp=d.header.stamp)
            w.write("/disparity", "stereo_msgs/msg/DisparityImage", t, serialize_message(d))
        if then is not None:
            then(w, t + 7 * MS)


def _colour_pixels(png, colour) -> int:
    import matplotlib.image as mpimg

    img = np.round(mpimg.imread(png)[:, :, :3] * 255).astype(int)
    return int((np.abs(img - np.array(colour)).max(axis=2) <= 1).sum())


def test_depth_frame_pairs_by_header_stamp_not_by_receive_order(tmp_path):
    """The newest depth (stamp 2) came first, an older one last; the disparities and left images
    came in another order again: the figure shows the disparity and left image of stamp 2."""
    from ntuhr_bringup.plot import BagContent, plot_bag

    bag = tmp_path / "shuffled"
    # receive order: left 2, 0, 3, 1 | depth 2, 1 | disparity 2, 1
    _stamped_bag(bag, left_stamps=[2, 0, 3, 1], depth_stamps=[2, 1], disparity_stamps=[2, 1])
    written = plot_bag(bag, tmp_path / "pics")
    png = next(p for p in written if p.name == "disparity_depth.png")
    assert _colour_pixels(png, COLOURS[2]) > 1000  # the left image of stamp 2 is drawn...
    assert all(_colour_pixels(png, COLOURS[k]) == 0 for k in (0, 1, 3))  # ...and no other
    frame = BagContent(bag).depth_frame()
    assert (frame.stamp_ns, frame.disparity_stamp_ns, frame.left_stamp_ns) == (S + 200 * MS,) * 3
    assert float(np.asarray(frame.depth.data).view(np.float32)[0]) == 3.0  # the depth of stamp 2
    assert float(np.asarray(frame.disparity.image.data).view(np.float32)[0]) == 12.0  # the disparity of stamp 2
    assert frame.title() == "/depth stamp 100.200000000 s; /disparity same stamp; left image same stamp"


def test_depth_frame_falls_back_to_the_nearest_stamp(tmp_path):
    from ntuhr_bringup.plot import BagContent, plot_bag

    bag = tmp_path / "gaps"
    # no left image and no disparity of stamp 2 (the newest depth); the left image of stamp 3
    # is the nearest (100 ms after) and was received first, that of stamp 0 last
    _stamped_bag(bag, left_stamps=[3, 0], depth_stamps=[2, 0], disparity_stamps=[1, 0])
    png = next(p for p in plot_bag(bag, tmp_path / "pics") if p.name == "disparity_depth.png")
    assert _colour_pixels(png, COLOURS[3]) > 1000 and _colour_pixels(png, COLOURS[0]) == 0
    frame = BagContent(bag).depth_frame()
    assert (frame.stamp_ns, frame.disparity_stamp_ns, frame.left_stamp_ns) == (S + 200 * MS, S + 100 * MS, S + 300 * MS)
    assert frame.title() == ("/depth stamp 100.200000000 s; /disparity nearest stamp 100.100000000 s (-100.0 ms); "
                             "left image nearest stamp 100.300000000 s (+100.0 ms)")


def test_face_boxes_are_drawn_on_the_left_image_of_their_stamp(tmp_path):
    """/faces of stamp 1 arrives after the left images of stamps 0..3: the face picture shows
    the image the boxes were found in (stamp 1), not the last one received."""
    from rclpy.serialization import serialize_message

    from ntuhr_bringup.conversions import faces_to_markers, ns_to_stamp
    from ntuhr_bringup.plot import plot_bag
    from ntuhr_common.types import FaceObservation

    def faces(w, t):
        markers = faces_to_markers([FaceObservation(4, (10, 10, 20, 24), "alice", 0.9, "front")],
                                   frame_id="left_camera_optical_frame", stamp=ns_to_stamp(S + 100 * MS * 1))
        w.write("/faces", "visualization_msgs/msg/MarkerArray", t, serialize_message(markers))

    bag = tmp_path / "faces"
    _stamped_bag(bag, left_stamps=[0, 1, 3, 2], depth_stamps=[], disparity_stamps=[], then=faces)
    png = next(p for p in plot_bag(bag, tmp_path / "pics") if p.name == "face_tracks.png")
    assert _colour_pixels(png, COLOURS[1]) > 1000
    assert all(_colour_pixels(png, COLOURS[k]) == 0 for k in (0, 2, 3))


def test_the_face_picture_shows_the_moment_most_people_were_named(tmp_path):
    from rclpy.serialization import serialize_message

    from ntuhr_bringup.conversions import faces_to_markers, ns_to_stamp
    from ntuhr_bringup.plot import BagContent
    from ntuhr_common.types import FaceObservation

    def faces(w, t):
        for k, people in enumerate([["unknown"], ["alice", "bob"], ["alice", "unknown"], []]):
            obs = [FaceObservation(i, (10 + 30 * i, 10, 20, 24), name, 0.9, "front") for i, name in enumerate(people)]
            msg = faces_to_markers(obs, frame_id="left_camera_optical_frame", stamp=ns_to_stamp(S + 100 * MS * k))
            w.write("/faces", "visualization_msgs/msg/MarkerArray", t + k, serialize_message(msg))

    bag = tmp_path / "named"
    _stamped_bag(bag, left_stamps=[0, 1, 2, 3], depth_stamps=[], disparity_stamps=[], then=faces)
    c = BagContent(bag)
    assert c.best_faces_score == (2, 2)
    assert c.names[0] == {"unknown", "alice"} and c.names[1] == {"bob", "unknown"}


def test_depth_at_draws_the_frame_of_that_time(tmp_path):
    """Frames k = 0..3 received 7 ms apart from the bag's start: --depth-at 0.010 s draws the
    frame received by then (stamp 1), not the newest (stamp 3)."""
    from ntuhr_bringup.plot import plot_bag

    bag = tmp_path / "timed"
    _stamped_bag(bag, left_stamps=[0, 1, 2, 3], depth_stamps=[], disparity_stamps=[0, 1, 2, 3])
    # receive times: left 0..3 at 7..28 ms, disparity 0..3 at 35..56 ms after the first message at 7 ms
    png = next(p for p in plot_bag(bag, tmp_path / "at", depth_at_s=0.035) if p.name == "disparity_depth.png")
    assert _colour_pixels(png, COLOURS[1]) > 1000 and _colour_pixels(png, COLOURS[3]) == 0
    res = subprocess.run([sys.executable, "-m", "ntuhr_bringup.cli", "plot", str(bag), "--depth-at", "-1"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "--depth-at" in res.stderr
