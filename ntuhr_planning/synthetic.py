"""Synthetic maps with a known structure, for tests and benchmarks."""

from __future__ import annotations

import numpy as np

from ntuhr_common.types import OccupancyMap, Pose2D


def bug_trap(
    *,
    size_m: float = 8.0,
    resolution: float = 0.05,
    cavity_m: float = 3.0,
    opening_m: float = 0.7,
    wall_m: float = 0.15,
) -> tuple[OccupancyMap, Pose2D, Pose2D]:
    """A square map with a cup-shaped trap whose mouth faces away from the goal.

    The start lies deep inside the cup, facing the goal; the goal lies outside, behind the
    cup's closed wall (1.5 m behind it, or half-way to the room's wall if nearer). Every straight-line (L2) attraction toward the goal leads into the
    closed wall: the deep local minimum of the report's Figure 5 experiment. The mouth is a
    corridor of width ``opening_m`` through the wall opposite the goal.

    Returns (map, start, goal), world units [m].
    """
    n = int(round(size_m / resolution))
    data = np.zeros((n, n), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100  # the room's outer wall
    c = n // 2
    half = int(round(cavity_m / 2 / resolution))
    t = max(1, int(round(wall_m / resolution)))
    lo, hi = c - half, c + half
    data[lo - t : lo, lo - t : hi + t] = 100  # bottom wall
    data[hi : hi + t, lo - t : hi + t] = 100  # top wall
    data[lo - t : hi + t, hi : hi + t] = 100  # right wall (faces the goal)
    data[lo - t : hi + t, lo - t : lo] = 100  # left wall, with the mouth cut into it
    mouth = int(round(opening_m / 2 / resolution))
    data[c - mouth : c + mouth, lo - t : lo] = 0
    omap = OccupancyMap(data=data, resolution=resolution)
    inside_x = (hi - 0.5 / resolution) * resolution  # 0.5 m in front of the closed wall
    start = Pose2D(inside_x, c * resolution, 0.0)
    outside = (hi + t) * resolution  # the closed wall's outer face [m]
    goal = Pose2D(outside + min(1.5, (size_m - resolution - outside) / 2), c * resolution, 0.0)
    return omap, start, goal
