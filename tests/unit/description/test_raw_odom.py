"""/odom as the state node sends it: the bytes OdometryBytes fills in are, read back by rclpy,
the message odometry_to_msg builds from the same numbers."""

from __future__ import annotations

import numpy as np
import pytest

from ntuhr_description.raw_odom import OdometryBytes

pytestmark = pytest.mark.unit


def test_packed_bytes_are_the_message_odometry_to_msg_builds():
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message, serialize_message

    from ntuhr_bringup.conversions import ns_to_stamp, odometry_to_msg

    rng = np.random.default_rng(0)
    for k in range(20):
        frame, child = "o" * int(rng.integers(0, 9)), "base_" + "l" * int(rng.integers(0, 9))
        variances = {int(i): float(rng.uniform(0, 1)) for i in rng.choice(36, size=int(rng.integers(0, 6)))}
        odom = OdometryBytes(frame, child, pose_variances=variances)
        ns = 0 if k == 0 else int(rng.integers(0, 2**31 * 10**9))
        p, q, tw = rng.normal(size=3), rng.normal(size=4), rng.normal(size=6)
        data = odom.pack(ns, p.tolist(), q.tolist(), tw.tolist())
        msg = odometry_to_msg(p, q, tw, frame_id=frame, child_frame_id=child, stamp=ns_to_stamp(ns),
                              pose_variances=variances)
        # rclpy leaves padding bytes uninitialised: the bytes are compared through its deserialisation
        assert deserialize_message(data, Odometry) == msg
        assert len(data) == len(serialize_message(msg))


def test_twist_variances_and_bad_input():
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message

    got = deserialize_message(OdometryBytes("odom", "base_link", twist_variances={35: 0.5}).pack(
        1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 6), Odometry)
    assert got.twist.covariance[35] == 0.5 and sum(got.twist.covariance) == 0.5
    assert got.header.stamp.nanosec == 1 and got.pose.pose.position.z == 3.0
    with pytest.raises(ValueError, match="index 36 is outside the 6x6 covariance"):
        OdometryBytes("odom", "base_link", pose_variances={36: 1.0})
    with pytest.raises(ValueError, match="value nan at 0 is not finite"):
        OdometryBytes("odom", "base_link", pose_variances={0: float("nan")})
    with pytest.raises(ValueError, match="need 3, 4 and 6 numbers, got 2, 4 and 6"):
        OdometryBytes("odom", "base_link").pack(0, (1.0, 2.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 6)
