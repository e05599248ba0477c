"""/tf as the state node sends it: the bytes TFBytes fills in are rclpy's serialisation of the
same TFMessage, and the batched joint transforms are joint_transforms' values."""

from __future__ import annotations

import numpy as np
import pytest

from ntuhr_common.geometry import matrices_to_quaternions, matrix_to_quaternion
from ntuhr_description.estimation import _exp_so3
from ntuhr_description.raw_tf import TFBytes
from ntuhr_description.robot_model import load_model
from ntuhr_description.transforms import JointTransforms, joint_transforms

pytestmark = pytest.mark.unit


def test_packed_bytes_are_rclpys_serialisation():
    pytest.importorskip("tf2_msgs")
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage

    rng = np.random.default_rng(0)
    for n in (0, 1, 2, 25):
        frames = [("p" * int(rng.integers(0, 7)), "child_" + "c" * int(rng.integers(0, 9))) for _ in range(n)]
        tf = TFBytes(frames)
        ns = int(rng.integers(0, 2**31 * 10**9))
        numbers = rng.normal(size=(n, 7)).tolist()
        msg = TFMessage()
        for (parent, child), v in zip(frames, numbers, strict=True):
            t = TransformStamped()
            t.header.stamp.sec, t.header.stamp.nanosec = divmod(ns, 10**9)
            t.header.frame_id, t.child_frame_id = parent, child
            tr, r = t.transform.translation, t.transform.rotation
            tr.x, tr.y, tr.z, r.x, r.y, r.z, r.w = v
            msg.transforms.append(t)
        data = tf.pack(ns, numbers)
        assert deserialize_message(data, TFMessage) == msg
        # rclpy leaves padding bytes uninitialised: the bytes are compared through its deserialisation
        assert len(data) <= len(serialize_message(msg))
    with pytest.raises(ValueError, match="2 transforms for 1 frames"):
        TFBytes([("a", "b")]).pack(0, [[0.0] * 7] * 2)


def test_batched_joint_transforms_are_joint_transforms_values():
    model = load_model("ntuhr2")
    names = list(reversed(model.joint_names)) + ["not_a_joint"]
    batch = JointTransforms(model, names)
    rng = np.random.default_rng(1)
    for k in range(50):
        q = np.zeros(len(names)) if k == 0 else rng.uniform(-2, 2, len(names))
        t, quat = batch(q)
        ref = joint_transforms(model, names, q)
        assert [(a, b) for a, b, _ in ref] == list(zip(batch.parents, batch.children, strict=True))
        for i, (_, _, T) in enumerate(ref):
            np.testing.assert_allclose(t[i], T[:3, 3], atol=1e-15)
            np.testing.assert_allclose(quat[i], matrix_to_quaternion(T[:3, :3]), atol=1e-15)
    with pytest.raises(ValueError, match="not finite"):
        batch(np.full(len(names), np.nan))
    Rs = np.array([_exp_so3(rng.normal(size=3) * 2) for _ in range(500)] + [np.diag([1.0, -1, -1]),
                                                                             np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1])])
    np.testing.assert_array_equal(matrices_to_quaternions(Rs), [matrix_to_quaternion(R) for R in Rs])
