"""Stereo node in-process: a synthetic pair in, /disparity /depth /points compared with the truth."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, PointCloud2
from stereo_msgs.msg import DisparityImage

from ntuhr_bringup.conversions import (
    array_to_image,
    camera_info_to_msg,
    image_to_array,
    ns_to_stamp,
)
from ntuhr_bringup.runtime import QOS_SENSOR
from ntuhr_vision.calibration import ideal_camera_infos
from ntuhr_vision.depth import StereoCamera
from ntuhr_vision.stereo_node import StereoNode
from ntuhr_vision.synthetic import step_pair
from tests.helpers import NodeHarness, harness_factory, parameter_overrides, spin_until

pytestmark = pytest.mark.node

CAM = StereoCamera()


def info_msg(info, stamp) -> CameraInfo:
    return camera_info_to_msg(info.width, info.height, info.k, info.p, d=info.d, r=info.r,
                              frame_id="left_camera_optical_frame", stamp=stamp)


class Harness(NodeHarness):
    def __init__(self, ctx, **params) -> None:
        super().__init__(ctx, StereoNode(context=ctx, parameter_overrides=parameter_overrides(params)), "vision_test_io")
        self.got: dict[str, list] = {"disparity": [], "depth": [], "points": []}
        self.io.create_subscription(DisparityImage, "/disparity", self.got["disparity"].append, QOS_SENSOR)
        self.io.create_subscription(Image, "/depth", self.got["depth"].append, QOS_SENSOR)
        self.io.create_subscription(PointCloud2, "/points", self.got["points"].append, QOS_SENSOR)
        self.pub = {s: self.io.create_publisher(Image, f"/stereo/{s}/image_raw", QOS_SENSOR)
                    for s in ("left", "right")}
        self.pub_info = {s: self.io.create_publisher(CameraInfo, f"/stereo/{s}/camera_info", QOS_SENSOR)
                         for s in ("left", "right")}
        spin_until(self.ex, lambda: all(p.get_subscription_count() > 0 for p in
                                        [*self.pub.values(), *self.pub_info.values()]), 10.0, "discovery")

    def send_infos(self, stamp) -> None:
        left, right = ideal_camera_infos()
        self.pub_info["left"].publish(info_msg(left, stamp))
        self.pub_info["right"].publish(info_msg(right, stamp))

    def send_pair(self, left, right, stamp_l, stamp_r=None, encoding="rgb8") -> None:
        frame = "left_camera_optical_frame"
        self.pub["left"].publish(array_to_image(left, encoding, stamp=stamp_l, frame_id=frame))
        self.pub["right"].publish(array_to_image(right, encoding, stamp=stamp_r or stamp_l, frame_id=frame))



@pytest.fixture
def harness(ros_context):
    yield from harness_factory(Harness, ros_context)


def test_pair_in_depth_out_matches_truth(harness) -> None:
    h = harness()
    pair = step_pair(CAM.disparity_of(1.0), CAM.disparity_of(0.45), rng=np.random.default_rng(0))
    stamp = ns_to_stamp(1_000_000_000)
    h.send_infos(stamp)
    spin_until(h.ex, lambda: h.node._infos["right"] is not None, 5.0, "camera_info")
    h.send_pair(pair.left, pair.right, stamp)
    spin_until(h.ex, lambda: all(h.got.values()), 20.0, "/disparity, /depth and /points")

    depth = image_to_array(h.got["depth"][0])
    assert h.got["depth"][0].header.stamp == stamp
    assert h.got["depth"][0].header.frame_id == "left_camera_optical_frame"
    truth = CAM.fx * CAM.baseline_m / pair.disparity
    ok = np.isfinite(depth)
    assert ok[~pair.occluded].mean() > 0.85  # most visible pixels carry a checked depth
    rel = np.abs(depth[ok] - truth[ok]) / truth[ok]
    assert np.mean(rel < 0.03) > 0.98
    assert np.isnan(depth[pair.occluded]).mean() > 0.9  # occlusions stay unknown in /depth

    dmsg = h.got["disparity"][0]
    disp = image_to_array(dmsg.image)
    assert dmsg.f == pytest.approx(CAM.fx) and dmsg.t == pytest.approx(CAM.baseline_m)
    vis = ~pair.occluded
    assert np.mean(np.abs(disp[vis] - pair.disparity[vis]) <= 1) > 0.98
    assert disp.min() >= dmsg.min_disparity - 1 and disp.max() <= dmsg.max_disparity

    cloud = h.got["points"][0]
    rec = np.frombuffer(bytes(cloud.data), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    assert cloud.width == rec.size > 1000 and [f.name for f in cloud.fields] == ["x", "y", "z", "rgb"]
    assert np.all((rec["z"] > 0.3) & (rec["z"] < 1.2))
    assert h.node.diag.counter("frames") == 1


def test_unmatched_stamps_are_dropped_and_counted(harness) -> None:
    h = harness(sync_tolerance_s=0.005)
    pair = step_pair(10.0, 20.0, size=(160, 120), rng=np.random.default_rng(1))
    h.send_infos(ns_to_stamp(1))
    h.send_pair(pair.left, pair.right, ns_to_stamp(2_000_000_000), ns_to_stamp(2_100_000_000))
    h.send_pair(pair.left, pair.right, ns_to_stamp(3_000_000_000), ns_to_stamp(3_100_000_000))
    h.send_pair(pair.left, pair.right, ns_to_stamp(4_000_000_000), ns_to_stamp(4_100_000_000))
    spin_until(h.ex, lambda: h.node.diag.counter("unmatched_frames") >= 2, 10.0, "unmatched count")
    assert h.node.processed == 0 and not h.got["depth"]


def test_bad_input_is_reported_and_the_node_keeps_serving(harness) -> None:
    h = harness(use_default_camera_info=True)
    pair = step_pair(8.0, 16.0, size=(160, 120), rng=np.random.default_rng(2))
    # sizes that differ
    h.send_pair(pair.left, pair.right[:100], ns_to_stamp(1_000_000_000))
    spin_until(h.ex, lambda: "differ in size" in h.node.diag.message, 10.0, "size diagnostics")
    assert h.node.diag.level == 2  # ERROR
    # an unsupported encoding
    d16 = np.zeros((120, 160), np.uint16)
    h.send_pair(d16, d16, ns_to_stamp(2_000_000_000), encoding="16UC1")
    spin_until(h.ex, lambda: "16UC1" in h.node.diag.message, 10.0, "encoding diagnostics")
    # a stamp older than the last pair
    h.send_pair(pair.left, pair.right, ns_to_stamp(500_000_000))
    spin_until(h.ex, lambda: h.node.diag.counter("stale_frames") >= 1, 10.0, "stale diagnostics")
    # and a good pair still comes through
    h.send_pair(pair.left, pair.right, ns_to_stamp(3_000_000_000))
    spin_until(h.ex, lambda: bool(h.got["depth"]), 20.0, "/depth after bad input")
    # the worker sets OK right after publishing
    spin_until(h.ex, lambda: h.node.diag.level == 0, 5.0, "status back to OK")
    assert h.node.diag.counter("bad_input") >= 3


def test_missing_camera_info_is_reported(harness) -> None:
    h = harness()
    pair = step_pair(8.0, 16.0, size=(160, 120), rng=np.random.default_rng(3))
    h.send_pair(pair.left, pair.right, ns_to_stamp(1_000_000_000))
    spin_until(h.ex, lambda: "no camera_info" in h.node.diag.message, 10.0, "camera_info diagnostics")
    assert not h.got["depth"]


def test_parameters_are_validated_by_the_core_config(harness) -> None:
    h = harness()
    res = h.node.set_parameters([Parameter("aggregation", value="box")])
    assert not res[0].successful and "aggregation" in res[0].reason
    res = h.node.set_parameters([Parameter("rectify", value="magic")])
    assert not res[0].successful and "rectify" in res[0].reason
    res = h.node.set_parameters([Parameter("num_disparities", value=32)])
    assert res[0].successful and h.node._config.num_disparities == 32


def test_vertical_offset_rectification_restores_the_rows(harness) -> None:
    from ntuhr_vision.rectify import shift_vertical

    h = harness(use_default_camera_info=True, rectify="vertical_offset")
    pair = step_pair(CAM.disparity_of(1.0), CAM.disparity_of(0.5), rng=np.random.default_rng(5))
    right = shift_vertical(pair.right, -3.0)  # the right camera sits 3 rows low
    h.send_pair(pair.left, right, ns_to_stamp(1_000_000_000))
    spin_until(h.ex, lambda: bool(h.got["depth"]), 20.0, "/depth")
    assert float(np.median(h.node._offsets)) == pytest.approx(3.0, abs=0.25)
    disp = image_to_array(h.got["disparity"][0].image)
    vis = ~pair.occluded
    assert np.mean(np.abs(disp[vis] - pair.disparity[vis]) <= 1) > 0.95


def test_calibration_rectification_with_distorted_camera_info(harness) -> None:
    """Non-ideal camera_info: the node rectifies through the maps and still matches."""
    import cv2

    from ntuhr_vision.calibration import CameraInfoData

    h = harness()
    pair = step_pair(CAM.disparity_of(1.0), CAM.disparity_of(0.5), rng=np.random.default_rng(6))
    left_ideal, right_ideal = ideal_camera_infos()
    dist = np.array([-0.03, 0.005, 0.0, 0.0, 0.0])
    k = left_ideal.k
    # distort the ideal images with the lens model the camera_info will announce
    grid = np.stack(np.meshgrid(np.arange(320, dtype=np.float32), np.arange(240, dtype=np.float32)),
                    axis=2).reshape(-1, 1, 2)
    und = cv2.undistortPoints(grid, k, dist, P=k).reshape(240, 320, 2)
    raw = [cv2.remap(img, und[..., 0], und[..., 1], cv2.INTER_LINEAR) for img in (pair.left, pair.right)]
    infos = [CameraInfoData(320, 240, k, d=dist, r=np.eye(3), p=i.p, camera_name=i.camera_name)
             for i in (left_ideal, right_ideal)]
    stamp = ns_to_stamp(1_000_000_000)
    h.pub_info["left"].publish(info_msg(infos[0], stamp))
    h.pub_info["right"].publish(info_msg(infos[1], stamp))
    spin_until(h.ex, lambda: h.node._infos["right"] is not None and h.node._infos["left"] is not None,
               5.0, "camera_info")
    h.send_pair(raw[0], raw[1], stamp)
    spin_until(h.ex, lambda: bool(h.got["disparity"]), 20.0, "/disparity")
    assert h.node._maps is not None and h.node._maps[1] is not None  # really rectified
    disp = image_to_array(h.got["disparity"][0].image)
    inner = ~pair.occluded
    inner[:20], inner[-20:], inner[:, :70], inner[:, -20:] = False, False, False, False
    assert np.mean(np.abs(disp[inner] - pair.disparity[inner]) <= 1) > 0.95


def test_disparity_and_points_are_built_only_for_a_subscriber(harness, monkeypatch) -> None:
    import ntuhr_vision.stereo_node as stereo_node

    built = {"disparity": 0, "points": 0}

    def counted(name, fn):
        def wrapper(*args, **kwargs):
            built[name] += 1
            return fn(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(stereo_node, "disparity_to_msg", counted("disparity", stereo_node.disparity_to_msg))
    monkeypatch.setattr(stereo_node, "points_to_cloud", counted("points", stereo_node.points_to_cloud))
    h = harness()
    for sub in [s for s in h.io.subscriptions if s.topic_name in ("/disparity", "/points")]:
        h.io.destroy_subscription(sub)
    spin_until(h.ex, lambda: h.node.pub_points.get_subscription_count() == 0
               and h.node.pub_disparity.get_subscription_count() == 0, 10.0, "unsubscribed")
    pair = step_pair(CAM.disparity_of(1.0), CAM.disparity_of(0.45), rng=np.random.default_rng(0))
    stamp = ns_to_stamp(1_000_000_000)
    h.send_infos(stamp)
    spin_until(h.ex, lambda: h.node._infos["right"] is not None, 5.0, "camera_info")
    h.send_pair(pair.left, pair.right, stamp)
    spin_until(h.ex, lambda: bool(h.got["depth"]), 20.0, "/depth")
    assert built == {"disparity": 0, "points": 0}
    assert np.isfinite(image_to_array(h.got["depth"][0])).mean() > 0.5

    # a subscriber that comes later gets both
    h.io.create_subscription(PointCloud2, "/points", h.got["points"].append, QOS_SENSOR)
    h.io.create_subscription(DisparityImage, "/disparity", h.got["disparity"].append, QOS_SENSOR)
    spin_until(h.ex, lambda: h.node.pub_points.get_subscription_count() > 0
               and h.node.pub_disparity.get_subscription_count() > 0, 10.0, "subscribed")
    later = ns_to_stamp(1_100_000_000)
    h.send_infos(later)
    h.send_pair(pair.left, pair.right, later)
    spin_until(h.ex, lambda: bool(h.got["points"]) and bool(h.got["disparity"]), 20.0, "/points and /disparity")
    assert built == {"disparity": 1, "points": 1}


def test_a_worker_error_after_the_context_went_away_is_not_reported(domain_id) -> None:
    """Ctrl-C shuts the context down while a pair may still be matching: its publish then
    fails, which is no bug and is not logged as one. Before that, an error is reported."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = StereoNode(context=ctx)
    try:
        node._internal_error(RuntimeError("a bug"))  # noqa: SLF001
        assert node.diag.level == 2 and "a bug" in node.diag.message
        node.diag.ok("matching")
        rclpy.shutdown(context=ctx)
        node._internal_error(RuntimeError("publisher's context is invalid"))  # noqa: SLF001
        assert node.diag.level == 0 and node.diag.message == "matching"
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
