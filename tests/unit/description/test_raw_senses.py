"""The state node's CDR reader gives the fields rclpy's own deserialisation gives, for
messages of every length and alignment, and refuses truncated or foreign bytes."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from ntuhr_description import raw_senses

pytestmark = pytest.mark.unit


def _stamp(msg, rng):
    msg.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
    msg.header.frame_id = "f" * int(rng.integers(0, 13))  # every alignment of what follows
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def test_fields_match_rclpys_deserialisation():
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, JointState

    rng = np.random.default_rng(0)
    for _ in range(200):
        m = Imu()
        ns = _stamp(m, rng)
        w, a = rng.normal(size=3), rng.normal(size=3) * 10
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = (float(v) for v in w)
        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = (float(v) for v in a)
        m.orientation_covariance[0] = -1.0
        assert raw_senses.imu(serialize_message(m)) == (ns, tuple(w), tuple(a))

        m = WrenchStamped()
        ns = _stamp(m, rng)
        m.wrench.force.x, m.wrench.force.z, m.wrench.torque.y = (float(v) for v in rng.normal(size=3))
        assert raw_senses.wrench_force_z(serialize_message(m)) == (ns, m.wrench.force.z)

        m = JointState()
        ns = _stamp(m, rng)
        n = int(rng.integers(0, 30))
        m.name = ["j" * int(rng.integers(1, 9)) + str(i) for i in range(n)]
        m.position = [float(v) for v in rng.normal(size=int(rng.integers(0, 30)) if rng.random() < 0.2 else n)]
        m.velocity = [float(v) for v in rng.normal(size=n)]
        t, names, pos = raw_senses.joint_state(serialize_message(m))
        assert (t, names) == (ns, tuple(m.name))
        np.testing.assert_array_equal(pos, np.asarray(m.position))


def test_truncated_or_foreign_bytes_are_refused_with_the_reason():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Imu, JointState

    js = JointState()
    js.header.frame_id = "x"
    js.name, js.position = ["a", "b"], [1.0, 2.0]
    data = serialize_message(js)
    end = data.index(struct.pack("<d", 2.0)) + 8  # the last position; velocity and effort are not read
    for cut in range(end):
        with pytest.raises(ValueError):
            raw_senses.joint_state(data[:cut])
    imu = serialize_message(Imu())
    for cut in (0, 3, 10, 100, 4 + 16 + 8 * (4 + 9 + 3 + 9 + 3) - 1):  # up to the last byte of linear_acceleration.z
        with pytest.raises(ValueError):
            raw_senses.imu(imu[:cut])
    with pytest.raises(ValueError, match="not plain CDR"):
        raw_senses.imu(b"\x00\x07\x00\x00" + imu[4:])
    js.name = ["a"] * 20
    with pytest.raises(ValueError, match="more than 10"):
        raw_senses.joint_state(serialize_message(js), max_joints=10)


def test_the_simulations_bytes_are_the_messages_conversions_build():
    """ImuBytes, WrenchBytes and JointStateBytes read back by rclpy are imu_to_msg's,
    wrench_to_msg's and joint_state_to_msg's messages of the same numbers (every alignment of
    the frame and joint names)."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import Imu, JointState

    from ntuhr_bringup.conversions import imu_to_msg, joint_state_to_msg, ns_to_stamp, wrench_to_msg

    rng = np.random.default_rng(3)
    for k in range(40):
        ns = 0 if k == 0 else int(rng.integers(0, 2**31 * 10**9))
        frame = "f" * int(rng.integers(0, 13))
        w, a, f, t = (rng.normal(size=3) for _ in range(4))
        vg, va = (float(v) for v in rng.uniform(0, 1, 2))
        data = raw_senses.ImuBytes(frame, angular_velocity_variance=vg, linear_acceleration_variance=va).pack(ns, w, a)
        want = imu_to_msg(w, a, frame_id=frame, stamp=ns_to_stamp(ns), angular_velocity_variance=vg,
                          linear_acceleration_variance=va)
        # rclpy leaves padding bytes uninitialised: compared through its deserialisation
        assert deserialize_message(data, Imu) == want and len(data) == len(serialize_message(want))
        data = raw_senses.WrenchBytes(frame).pack(ns, f, t)
        assert deserialize_message(data, WrenchStamped) == wrench_to_msg(f, t, frame_id=frame, stamp=ns_to_stamp(ns))
        names = [f"j{'x' * int(rng.integers(0, 5))}{i}" for i in range(int(rng.integers(0, 30)))]
        q, dq, e = (rng.normal(size=len(names)) for _ in range(3))
        data = raw_senses.JointStateBytes(names).pack(ns, q, dq, e)
        want = joint_state_to_msg(names, q, dq, e, stamp=ns_to_stamp(ns))
        assert deserialize_message(data, JointState) == want
        # and the state node's reader reads them
        assert raw_senses.joint_state(data)[0] == ns and raw_senses.joint_state(data)[1] == tuple(names)
    with pytest.raises(ValueError, match=r"2 velocities for 3 joints"):
        raw_senses.JointStateBytes(["a", "b", "c"]).pack(0, np.zeros(3), np.zeros(2), np.zeros(3))
