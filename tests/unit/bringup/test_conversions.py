"""Message conversions of ntuhr_bringup.ros: round trips, padding, endianness, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image
from visualization_msgs.msg import Marker, MarkerArray

from ntuhr_bringup.ros import (
    ImageConversionError,
    MessageError,
    array_to_image,
    faces_to_markers,
    footsteps_to_markers,
    image_to_array,
    map_to_occupancy_grid,
    markers_to_faces,
    markers_to_footsteps,
    ns_to_stamp,
    occupancy_grid_to_map,
    path_to_poses,
    pose2d_to_pose,
    pose2d_to_pose_stamped,
    pose_to_pose2d,
    poses_to_path,
    stamp_to_ns,
)
from ntuhr_common.types import FaceObservation, Footstep, OccupancyMap, Pose2D

pytestmark = pytest.mark.unit

RNG = np.random.default_rng(7)
SAMPLES = {
    "rgb8": RNG.integers(0, 256, (5, 7, 3), dtype=np.uint8),
    "bgr8": RNG.integers(0, 256, (4, 3, 3), dtype=np.uint8),
    "mono8": RNG.integers(0, 256, (6, 9), dtype=np.uint8),
    "16UC1": RNG.integers(0, 65536, (3, 5), dtype=np.uint16),
    "32FC1": RNG.normal(size=(4, 6)).astype(np.float32),
}


@pytest.mark.parametrize("encoding", sorted(SAMPLES))
def test_image_round_trip(encoding):
    arr = SAMPLES[encoding]
    msg = array_to_image(arr, encoding, frame_id="cam")
    assert msg.encoding == encoding and msg.header.frame_id == "cam"
    back = image_to_array(deserialize_message(serialize_message(msg), Image))
    np.testing.assert_array_equal(back, arr)
    assert back.dtype == arr.dtype


def test_depth_nan_survives():
    depth = np.full((2, 3), np.nan, np.float32)
    depth[0, 1] = 1.25
    back = image_to_array(array_to_image(depth, "32FC1"))
    assert np.isnan(back[1]).all() and back[0, 1] == np.float32(1.25)


@pytest.mark.parametrize("encoding", ["rgb8", "16UC1", "32FC1"])
def test_row_padding_is_removed(encoding):
    arr = SAMPLES[encoding]
    msg = array_to_image(arr, encoding)
    pad = 6 if encoding == "16UC1" else 8
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)
    padded = np.concatenate([rows, np.full((msg.height, pad), 0xAB, np.uint8)], axis=1)
    msg.step += pad
    msg.data = padded.tobytes()
    np.testing.assert_array_equal(image_to_array(msg), arr)


@pytest.mark.parametrize("encoding", ["16UC1", "32FC1"])
def test_big_endian_data_is_swapped(encoding):
    arr = SAMPLES[encoding]
    msg = array_to_image(arr, encoding)
    msg.is_bigendian = 1
    msg.data = arr.astype(arr.dtype.newbyteorder(">")).tobytes()
    np.testing.assert_array_equal(image_to_array(msg), arr)


def _image(encoding="rgb8", w=4, h=3, step=None, nbytes=None):
    msg = Image(encoding=encoding, width=w, height=h)
    msg.step = step if step is not None else w * 3
    msg.data = bytes(nbytes if nbytes is not None else msg.step * h)
    return msg


def test_unsupported_encoding_is_rejected():
    with pytest.raises(ImageConversionError, match="unsupported image encoding 'yuv422'"):
        image_to_array(_image("yuv422"))


def test_empty_image_is_rejected():
    with pytest.raises(ImageConversionError, match=r"image is empty \(0x3\)"):
        image_to_array(_image(w=0))


def test_short_data_is_rejected():
    with pytest.raises(ImageConversionError, match="image data has 35 bytes, expected step\\*height"):
        image_to_array(_image(nbytes=35))


def test_step_smaller_than_row_is_rejected():
    with pytest.raises(ImageConversionError, match="step 8 is smaller than a rgb8 row of width 4"):
        image_to_array(_image(step=8))


def test_step_not_multiple_of_pixel_size_is_rejected():
    with pytest.raises(ImageConversionError, match="step 11 is not a multiple of 2"):
        image_to_array(_image("16UC1", w=4, step=11, nbytes=33))


def test_array_of_wrong_dtype_is_rejected():
    with pytest.raises(ImageConversionError, match="32FC1 needs a float32 array, got float64"):
        array_to_image(np.zeros((2, 2)), "32FC1")


def test_array_of_wrong_shape_is_rejected():
    with pytest.raises(ImageConversionError, match=r"rgb8 needs shape \(H, W, 3\)"):
        array_to_image(np.zeros((2, 2), np.uint8), "rgb8")


@settings(max_examples=150, deadline=None)
@given(
    encoding=st.sampled_from(["rgb8", "mono8", "16UC1", "32FC1", "bgr8", "weird", ""]),
    w=st.integers(-1, 6),
    h=st.integers(-1, 6),
    step=st.integers(0, 40),
    nbytes=st.integers(0, 200),
    big=st.booleans(),
)
def test_malformed_images_give_clear_errors_never_crashes(encoding, w, h, step, nbytes, big):
    msg = Image(encoding=encoding, width=max(w, 0), height=max(h, 0), step=step, is_bigendian=int(big))
    msg.data = bytes(nbytes)
    try:
        arr = image_to_array(msg)
    except ImageConversionError as exc:
        assert str(exc)
    else:
        assert arr.shape[0] == msg.height and arr.shape[1] == msg.width


def test_pose_round_trip_and_yaw_wrap():
    for yaw in (-3.1, -1.0, 0.0, 0.5, 3.1):
        p = pose_to_pose2d(pose2d_to_pose(Pose2D(1.5, -2.0, yaw)))
        assert (p.x, p.y) == (1.5, -2.0) and math.isclose(p.yaw, yaw, abs_tol=1e-12)


def test_non_finite_and_zero_quaternions_are_rejected():
    pose = pose2d_to_pose(Pose2D(0, 0, 0))
    pose.position.x = float("nan")
    with pytest.raises(MessageError, match="position .* is not finite"):
        pose_to_pose2d(pose)
    pose = pose2d_to_pose(Pose2D(0, 0, 0))
    pose.orientation.w = 0.0
    with pytest.raises(MessageError, match="zero length"):
        pose_to_pose2d(pose)


def test_pose_stamped_and_path():
    ps = pose2d_to_pose_stamped(Pose2D(1, 2, 0.3), "map", ns_to_stamp(1_500_000_000))
    assert ps.header.frame_id == "map" and stamp_to_ns(ps.header.stamp) == 1_500_000_000
    poses = [Pose2D(i * 0.1, 0.0, 0.1 * i) for i in range(5)]
    back = path_to_poses(poses_to_path(poses, "map"))
    assert [round(p.yaw, 9) for p in back] == [round(p.yaw, 9) for p in poses]


def test_occupancy_grid_round_trip_keeps_metadata():
    data = RNG.choice(np.array([-1, 0, 100], np.int8), size=(5, 8))
    m = OccupancyMap(data, 0.05, origin_x=-1.0, origin_y=2.5, frame_id="map")
    msg = map_to_occupancy_grid(m)
    assert (msg.info.width, msg.info.height) == (8, 5)
    back = occupancy_grid_to_map(msg)
    np.testing.assert_array_equal(back.data, data)
    assert math.isclose(back.resolution, 0.05, rel_tol=1e-6)  # float32 on the wire
    assert (back.origin_x, back.origin_y, back.frame_id) == (-1.0, 2.5, "map")
    # row 0 is the bottom: cell (0, 0) centre is origin + res/2
    assert back.cell_to_world(0, 0) == pytest.approx((-0.975, 2.525))


def test_bad_occupancy_grids_are_rejected():
    msg = map_to_occupancy_grid(OccupancyMap(np.zeros((2, 2), np.int8), 0.1))
    msg.info.width = 3
    with pytest.raises(MessageError, match="has 4 cells, expected 3x2 = 6"):
        occupancy_grid_to_map(msg)
    msg = map_to_occupancy_grid(OccupancyMap(np.zeros((2, 2), np.int8), 0.1))
    msg.info.resolution = 0.0
    with pytest.raises(MessageError, match="resolution 0.0 is not positive"):
        occupancy_grid_to_map(msg)
    msg = map_to_occupancy_grid(OccupancyMap(np.zeros((2, 2), np.int8), 0.1))
    msg.info.width = msg.info.height = 0
    msg.data = []
    with pytest.raises(MessageError, match=r"empty \(0x0\)"):
        occupancy_grid_to_map(msg)


def test_footsteps_contract():
    steps = [Footstep("left" if i % 2 else "right", 0.06 * i, 0.04 * (-1) ** (i + 1), 0.0) for i in range(6)]
    msg = footsteps_to_markers(steps, frame_id="map", sole_size=(0.1, 0.06, 0.01))
    assert msg.markers[0].action == Marker.DELETEALL
    body = msg.markers[1:]
    assert [m.id for m in body] == list(range(6))
    assert all(m.type == Marker.CUBE and m.header.frame_id == "map" for m in body)
    assert [m.ns for m in body] == [s.side for s in steps]
    assert (body[0].scale.x, body[0].scale.y) == (0.1, 0.06)
    back = markers_to_footsteps(deserialize_message(serialize_message(msg), MarkerArray))
    assert [(s.side, round(s.x, 9), round(s.y, 9)) for s in back] == [
        (s.side, round(s.x, 9), round(s.y, 9)) for s in steps
    ]


def test_footsteps_out_of_order_ids_are_sorted_and_bad_ones_rejected():
    msg = footsteps_to_markers([Footstep("right", 0, 0, 0), Footstep("left", 0.1, 0, 0)])
    msg.markers[1].id, msg.markers[2].id = 5, 2
    assert [s.side for s in markers_to_footsteps(msg)] == ["left", "right"]
    msg.markers[1].ns = "middle"
    with pytest.raises(MessageError, match="has ns 'middle'"):
        markers_to_footsteps(msg)
    msg = footsteps_to_markers([Footstep("right", 0, 0, 0), Footstep("left", 0.1, 0, 0)])
    msg.markers[2].id = msg.markers[1].id
    with pytest.raises(MessageError, match="footstep id 0 appears twice"):
        markers_to_footsteps(msg)


def test_faces_contract():
    faces = [
        FaceObservation(3, (10, 20, 30, 40), "alice", 0.9, "front"),
        FaceObservation(7, (100, 50, 20, 25), "unknown", 0.4, "left"),
    ]
    msg = faces_to_markers(faces, frame_id="left_camera_optical_frame")
    assert msg.markers[1].text == "identity=alice;view=front;confidence=0.900"
    assert msg.markers[1].ns == "faces" and msg.markers[1].id == 3
    back = markers_to_faces(deserialize_message(serialize_message(msg), MarkerArray))
    assert [(f.track_id, f.box, f.identity, f.view) for f in back] == [
        (f.track_id, f.box, f.identity, f.view) for f in faces
    ]
    msg.markers[1].text = "identity=alice"
    with pytest.raises(MessageError, match="malformed text"):
        markers_to_faces(msg)


def test_shared_types_validate():
    with pytest.raises(ValueError, match="side 'up'"):
        Footstep("up", 0, 0, 0)
    with pytest.raises(ValueError, match="not finite"):
        Pose2D(float("inf"), 0, 0)
    with pytest.raises(ValueError, match="resolution -1"):
        OccupancyMap(np.zeros((2, 2), np.int8), -1)
    with pytest.raises(ValueError, match="non-empty 2-D"):
        OccupancyMap(np.zeros((0, 2), np.int8), 0.1)
    with pytest.raises(ValueError, match="confidence 1.5"):
        FaceObservation(1, (0, 0, 1, 1), confidence=1.5)
