"""The robot's transform tree from its model and joint angles: robot_state_publisher's job.

Pure core (numpy; no rclpy). :func:`fixed_transforms` gives every fixed joint of the URDF
(``base_link`` -> ``pelvis``, the soles, the hands, the camera mounts and optical frames)
once, for ``/tf_static``; :func:`joint_transforms` gives every movable joint's child frame
in its parent at the measured angles, for ``/tf``. Each is ``(parent, child, (4, 4))``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ntuhr_common.geometry import matrices_to_quaternions
from ntuhr_description.robot_model import RobotModel

Transform = tuple[str, str, np.ndarray]


def fixed_transforms(model: RobotModel) -> list[Transform]:
    """(parent, child, T_parent_child) of every fixed joint, in the URDF's order."""
    return [(j.parent, j.child, j.origin.copy()) for j in model.joints.values() if not j.movable]


def joint_transforms(model: RobotModel, names: Sequence[str], positions: Sequence[float]) -> list[Transform]:
    """(parent, child, T_parent_child) of each movable joint named in ``names`` at its
    angle in ``positions`` [rad]; names the model does not have are skipped.

    Raises ``ValueError`` when the two lengths differ or an angle is not finite."""
    if len(names) != len(positions):
        raise ValueError(f"{len(names)} joint names but {len(positions)} positions")
    out = []
    for n, q in zip(names, positions, strict=True):
        j = model.joints.get(n)
        if j is None or not j.movable:
            continue
        q = float(q)
        if not math.isfinite(q):
            raise ValueError(f"joint {n!r} position {q} is not finite")
        out.append((j.parent, j.child, j.motion(q)))
    return out


class JointTransforms:
    """:func:`joint_transforms` for one fixed list of joint names, batched in numpy (the state
    node's ``/tf`` at 50 Hz: one call instead of a 4x4 matrix and a quaternion per joint).

    ``names`` as a ``/joint_states`` message lists them; the movable ones the model has are
    kept, in that order (:attr:`parents`, :attr:`children`, :attr:`index`: their positions in
    ``names``). :meth:`__call__` gives their translations (n, 3) and quaternions (n, 4,
    x y z w) at ``positions``: the same values as :func:`joint_transforms` followed by
    :func:`~ntuhr_common.geometry.matrix_to_quaternion`, to rounding.
    """

    def __init__(self, model: RobotModel, names: Sequence[str]) -> None:
        keep = [(i, model.joints[n]) for i, n in enumerate(names) if n in model.joints and model.joints[n].movable]
        self.names = tuple(names)
        self.index = np.array([i for i, _ in keep], dtype=np.intp)
        joints = [j for _, j in keep]
        self.parents = [j.parent for j in joints]
        self.children = [j.child for j in joints]
        origins = np.array([j.origin for j in joints], dtype=float).reshape(-1, 4, 4)
        self._R0 = origins[:, :3, :3]
        self._t0 = origins[:, :3, 3]
        axes = np.array([j.axis for j in joints], dtype=float).reshape(-1, 3)
        self._prismatic = np.array([j.type == "prismatic" for j in joints], dtype=bool)
        self._axis_in_parent = np.einsum("nij,nj->ni", self._R0, axes)  # prismatic: motion direction
        K = np.zeros((len(joints), 3, 3))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
        K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = axes[:, 2], -axes[:, 1], axes[:, 0]
        self._K = K
        self._KK = K @ K

    def __len__(self) -> int:
        return len(self.children)

    def __call__(self, positions: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = np.asarray(positions, dtype=float)
        if q.shape != (len(self.names),):
            raise ValueError(f"{len(self.names)} joint names but {q.size} positions")
        q = q[self.index]
        if not np.all(np.isfinite(q)):
            bad = [self.names[i] for i, v in zip(self.index, q, strict=True) if not math.isfinite(v)]
            raise ValueError(f"joint {bad[0]!r} position is not finite")
        angle = np.where(self._prismatic, 0.0, q)
        R = np.eye(3) + np.sin(angle)[:, None, None] * self._K + (1.0 - np.cos(angle))[:, None, None] * self._KK
        R = self._R0 @ R
        t = self._t0 + np.where(self._prismatic, q, 0.0)[:, None] * self._axis_in_parent
        return t, matrices_to_quaternions(R)


def resolve(transforms: Sequence[Transform], root: str, link: str) -> np.ndarray:
    """(4, 4) pose of ``link`` in ``root`` by chaining ``transforms`` (a tree): what a tf
    listener computes; for tests and scripts."""
    parent: Mapping[str, tuple[str, np.ndarray]] = {c: (p, T) for p, c, T in transforms}
    T = np.eye(4)
    n = link
    seen = set()
    while n != root:
        if n not in parent or n in seen:
            raise ValueError(f"no chain of transforms from {root!r} to {link!r}")
        seen.add(n)
        p, Tp = parent[n]
        T = Tp @ T
        n = p
    return T
