"""Message conversions of ntuhr_bringup.conversions: round trips, padding, endianness, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image
from visualization_msgs.msg import Marker, MarkerArray

from ntuhr_bringup.conversions import (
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
    quaternion_to_yaw,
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


# --------------------------------------------------------------------------------------
# Cameras, clouds, odometry, the senses
# --------------------------------------------------------------------------------------


def test_image_to_rgb_reorders_channels_and_refuses_depth():
    from ntuhr_bringup.conversions import image_to_rgb

    rgb = np.zeros((2, 3, 3), np.uint8)
    rgb[..., 0] = 200  # red
    for enc, arr in (("bgr8", rgb[..., ::-1].copy()), ("rgb8", rgb),
                     ("bgra8", np.dstack([rgb[..., ::-1], np.full((2, 3), 9, np.uint8)]))):
        assert image_to_rgb(array_to_image(arr, enc))[0, 0].tolist() == [200, 0, 0], enc
    assert image_to_rgb(array_to_image(rgb[..., 0], "mono8")).shape == (2, 3)
    with pytest.raises(ImageConversionError, match="not a colour or mono8"):
        image_to_rgb(array_to_image(np.zeros((2, 3), np.float32), "32FC1"))


def test_camera_info_round_trip_and_refusals():
    from ntuhr_bringup.conversions import camera_info_to_data, camera_info_to_msg
    from ntuhr_vision.calibration import ideal_camera_infos

    _, right = ideal_camera_infos()
    msg = camera_info_to_msg(right.width, right.height, right.k, right.p, d=right.d, r=right.r,
                             frame_id="right_camera_optical_frame", stamp=ns_to_stamp(5))
    back = camera_info_to_data(serialize_round_trip(msg))
    assert np.allclose(back.p, right.p) and np.allclose(back.k, right.k) and np.allclose(back.r, np.eye(3))
    assert (back.width, back.height) == (right.width, right.height)
    msg.k = [0.0] * 9
    with pytest.raises(MessageError, match="right_camera_optical_frame.*uncalibrated"):
        camera_info_to_data(msg)
    msg = camera_info_to_msg(right.width, right.height, right.k, right.p)
    with pytest.raises(MessageError, match="exceeds the limit"):
        camera_info_to_data(msg, max_pixels=100)


def test_point_cloud_round_trip():
    from ntuhr_bringup.conversions import cloud_to_points, points_to_cloud

    pts = np.array([[0.1, -0.2, 1.5], [0.0, 0.0, 0.5]], np.float32)
    cols = np.array([[255, 128, 1], [0, 0, 0]], np.uint8)
    cloud = serialize_round_trip(points_to_cloud(pts, cols, frame_id="f", stamp=ns_to_stamp(3)))
    assert (cloud.width, cloud.height, cloud.point_step, cloud.header.frame_id) == (2, 1, 16, "f")
    xyz, rgb = cloud_to_points(cloud)
    assert np.array_equal(xyz, pts) and np.array_equal(rgb, cols)
    grey = cloud_to_points(points_to_cloud(pts, np.array([7, 9], np.uint8)))[1]
    assert grey.tolist() == [[7, 7, 7], [9, 9, 9]]
    with pytest.raises(MessageError, match=r"\(N, 3\)"):
        points_to_cloud(pts[:, :2])
    cloud.point_step = 12
    with pytest.raises(MessageError, match="not x, y, z, rgb"):
        cloud_to_points(cloud)


def test_disparity_message_marks_invalid_pixels_below_the_range():
    from ntuhr_bringup.conversions import disparity_to_msg

    d = np.array([[np.nan, 3.5, 10.0], [4.0, np.inf, 2.0]], np.float32)
    msg = serialize_round_trip(disparity_to_msg(d, focal_px=300.0, baseline_m=0.06, min_disparity=2,
                                                max_disparity=66, frame_id="cam"))
    img = image_to_array(msg.image)
    assert img[0, 0] == 1.0 and img[1, 1] == 1.0 and img[0, 1] == 3.5
    assert (msg.f, msg.t, msg.min_disparity, msg.max_disparity) == (300.0, pytest.approx(0.06), 2.0, 66.0)
    assert (msg.valid_window.x_offset, msg.valid_window.width, msg.valid_window.height) == (2, 0, 2)
    assert msg.image.header.frame_id == msg.header.frame_id == "cam"


def test_odometry_transform_and_senses():
    from ntuhr_bringup.conversions import (
        imu_to_arrays,
        imu_to_msg,
        joint_state_to_msg,
        odometry_to_arrays,
        odometry_to_msg,
        transform_to_msg,
        wrench_to_msg,
    )

    q = (0.0, 0.0, math.sin(0.25), math.cos(0.25))
    odom = serialize_round_trip(odometry_to_msg((1.0, 2.0, 0.3), q, (0.1, 0, 0, 0, 0, 0.2), frame_id="odom",
                                                child_frame_id="base_link", stamp=ns_to_stamp(7),
                                                pose_variances={0: 1e-4, 35: 2e-4}))
    xyz, xyzw = odometry_to_arrays(odom)
    assert xyz == (1.0, 2.0, 0.3) and np.allclose(xyzw, q)
    assert quaternion_to_yaw(odom.pose.pose.orientation) == pytest.approx(0.5)
    assert (odom.twist.twist.linear.x, odom.twist.twist.angular.z) == (0.1, 0.2)
    assert (odom.pose.covariance[0], odom.pose.covariance[35], odom.child_frame_id) == (1e-4, 2e-4, "base_link")
    odom.pose.pose.position.x = math.nan
    with pytest.raises(MessageError, match="not finite"):
        odometry_to_arrays(odom)

    tf = transform_to_msg("odom", "base_link", (1, 2, 3), q, ns_to_stamp(7))
    assert (tf.header.frame_id, tf.child_frame_id, tf.transform.translation.z, tf.transform.rotation.w) == (
        "odom", "base_link", 3.0, pytest.approx(q[3]))

    imu = serialize_round_trip(imu_to_msg((0.1, 0.2, 0.3), (0, 0, 9.81), frame_id="torso", stamp=ns_to_stamp(1),
                                          angular_velocity_variance=4e-6, linear_acceleration_variance=1e-3))
    assert imu_to_arrays(imu) == ((0.1, 0.2, 0.3), (0.0, 0.0, 9.81))
    assert imu.orientation_covariance[0] == -1.0 and imu.angular_velocity_covariance[8] == 4e-6
    js = serialize_round_trip(joint_state_to_msg(["a", "b"], np.array([0.5, -1.0]), [0.0, 1.0], [2.0, 3.0],
                                                 stamp=ns_to_stamp(2)))
    assert list(js.name) == ["a", "b"] and list(js.position) == [0.5, -1.0] and list(js.effort) == [2.0, 3.0]
    w = wrench_to_msg((1, 2, 300), (0.1, 0.2, 0.3), frame_id="l_sole", stamp=ns_to_stamp(2))
    assert (w.header.frame_id, w.wrench.force.z, w.wrench.torque.x) == ("l_sole", 300.0, 0.1)


def serialize_round_trip(msg):
    """The message as a subscriber gets it (through the CDR serialisation)."""
    return deserialize_message(serialize_message(msg), type(msg))
