"""Bag replay: a bag of stereo pairs (+ camera_info) played into the stereo node; every /depth
it publishes equals the core's depth for the same pair, and the truth within tolerance."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.replay

import rclpy  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from ntuhr_bringup.bag_ros import Player  # noqa: E402
from ntuhr_bringup.bags import BagWriter  # noqa: E402
from ntuhr_bringup.conversions import array_to_image, image_to_array, ns_to_stamp, stamp_to_ns  # noqa: E402
from ntuhr_bringup.runtime import QOS_SENSOR  # noqa: E402
from ntuhr_vision.calibration import ideal_camera_infos  # noqa: E402
from ntuhr_vision.depth import StereoCamera, disparity_to_depth  # noqa: E402
from ntuhr_vision.matching import compute_disparity  # noqa: E402
from ntuhr_vision.stereo_node import StereoNode  # noqa: E402
from ntuhr_vision.synthetic import step_pair  # noqa: E402
from tests.helpers import spin_until  # noqa: E402
from tests.node.test_stereo_node import info_msg  # noqa: E402

CAM = StereoCamera()
IMG = "sensor_msgs/msg/Image"
INFO = "sensor_msgs/msg/CameraInfo"


def write_stereo_bag(path: Path, pairs, period_ns: int = 400_000_000) -> list[int]:
    """A bag of these pairs, one per ``period_ns`` (slower than the node matches them: it
    keeps only the newest pair while it matches one)."""
    left_info, right_info = ideal_camera_infos()
    stamps = []
    with BagWriter(path) as w:
        st0 = ns_to_stamp(500_000_000)  # camera_info first, then with every pair
        w.write("/stereo/left/camera_info", INFO, 500_000_000, serialize_message(info_msg(left_info, st0)))
        w.write("/stereo/right/camera_info", INFO, 500_000_000, serialize_message(info_msg(right_info, st0)))
        for k, pair in enumerate(pairs):
            t = 1_000_000_000 + k * period_ns
            st = ns_to_stamp(t)
            w.write("/stereo/left/camera_info", INFO, t, serialize_message(info_msg(left_info, st)))
            w.write("/stereo/right/camera_info", INFO, t, serialize_message(info_msg(right_info, st)))
            for side, img in (("left", pair.left), ("right", pair.right)):
                msg = array_to_image(img, "rgb8", stamp=st, frame_id="left_camera_optical_frame")
                w.write(f"/stereo/{side}/image_raw", IMG, t + 1000, serialize_message(msg))
            stamps.append(t)
    return stamps


def test_stereo_bag_in_depth_out_equals_core(ros_context, tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    pairs = [step_pair(CAM.disparity_of(zb), CAM.disparity_of(zf), rng=rng)
             for zb, zf in ((1.2, 0.5), (0.9, 0.4), (1.5, 0.7))]
    from ntuhr_vision.stereo_node import PARAMETERS, matcher_config_from

    cfg = matcher_config_from({k: v[0] for k, v in PARAMETERS.items()})  # the node's matcher, as started
    # a pair per 3 matching times on this machine now (at least 2.5 Hz): the node keeps up and
    # drops none, however loaded the machine (a fixed 2.5 Hz was outrun under load)
    compute_disparity(pairs[0].left, pairs[0].right, cfg)  # once untimed: first-use costs are paid once
    t0 = time.perf_counter()
    compute_disparity(pairs[0].left, pairs[0].right, cfg)
    period_ns = max(400_000_000, int(3e9 * (time.perf_counter() - t0)))
    stamps = write_stereo_bag(tmp_path / "stereo", pairs, period_ns)

    node = StereoNode(context=ros_context)
    player = Player(tmp_path / "stereo", context=ros_context, wait_for_subscribers_s=10.0)
    io = rclpy.create_node("vision_replay_io", context=ros_context)
    depths: dict[int, np.ndarray] = {}
    io.create_subscription(Image, "/depth",
                           lambda m: depths.__setitem__(stamp_to_ns(m.header.stamp), image_to_array(m)),
                           QOS_SENSOR)
    ex = MultiThreadedExecutor(num_threads=2, context=ros_context)
    for n in (node, player, io):
        ex.add_node(n)
    try:
        spin_until(ex, lambda: node.count_publishers("/depth") > 0 and io.count_subscribers("/depth") > 0,
                   10.0, "discovery")
        thread = threading.Thread(target=player.play, daemon=True)
        thread.start()
        spin_until(ex, lambda: len(depths) == len(pairs), 30.0 + len(pairs) * period_ns * 1e-9, "one /depth per pair")
        thread.join(timeout=10.0)
    finally:
        player.stop()
        ex.shutdown()
        node.destroy_node()
        player.destroy_node()
        io.destroy_node()

    assert sorted(depths) == stamps
    for t, pair in zip(stamps, pairs, strict=True):
        core = disparity_to_depth(compute_disparity(pair.left, pair.right, cfg).raw, CAM, max_depth_m=5.0)
        got = depths[t]
        np.testing.assert_array_equal(np.isnan(got), np.isnan(core))
        np.testing.assert_allclose(got[np.isfinite(got)], core[np.isfinite(core)], rtol=1e-6)
        truth = CAM.fx * CAM.baseline_m / pair.disparity
        ok = np.isfinite(got)
        assert np.mean(np.abs(got[ok] - truth[ok]) / truth[ok] < 0.03) > 0.98
