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

from ntuhr_description.model import RobotModel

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
