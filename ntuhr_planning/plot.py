"""Pictures of a plan (like the report's Figures 1 and 6): map, C-space, tree, path, footsteps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ntuhr_common.types import Footstep, Pose2D
from ntuhr_description.feet import FootstepLimits, sole_corners

from .grid import ConfigurationSpace
from .rrt import Tree


def plot_plan(
    out: str | Path,
    cspace: ConfigurationSpace,
    *,
    start: Pose2D | None = None,
    goal: Pose2D | None = None,
    tree: Tree | None = None,
    path: np.ndarray | None = None,
    footsteps: list[Footstep] | None = None,
    limits: FootstepLimits | None = None,
    title: str = "",
    crop_margin_m: float | None = 1.0,
) -> Path:
    """Write a PNG; obstacles black, footprint inflation grey, tree thin, path thick,
    left soles blue, right soles red. With ``crop_margin_m``, the view is cropped to the
    tree, path and end points plus that margin when they cover less than half the map
    (so that the soles stay visible on large maps)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection, PolyCollection

    om = cspace.omap
    extent = (om.origin_x, om.origin_x + om.width * om.resolution, om.origin_y, om.origin_y + om.height * om.resolution)
    img = np.ones(cspace.shape)
    img[cspace.blocked] = 0.8
    img[cspace.raw_blocked] = 0.0
    aspect = om.height / om.width
    fig, ax = plt.subplots(figsize=(8, max(3.0, 8 * aspect)), dpi=120)
    ax.imshow(img, cmap="gray", vmin=0, vmax=1, origin="lower", extent=extent, interpolation="nearest")
    if tree is not None and tree.size > 1:
        ax.add_collection(LineCollection(tree.edges(), colors="tab:green", linewidths=0.4, alpha=0.6))
    if path is not None and len(path):
        ax.plot(path[:, 0], path[:, 1], "-", color="tab:orange", linewidth=1.8, label="path")
    if footsteps:
        lim = limits or FootstepLimits()
        corners = sole_corners(footsteps, lim.sole_length_m, lim.sole_width_m)
        colors = ["tab:blue" if s.side == "left" else "tab:red" for s in footsteps]
        ax.add_collection(PolyCollection(corners, facecolors="none", edgecolors=colors, linewidths=0.6))
    if start is not None:
        ax.plot(start.x, start.y, "o", color="tab:green", markersize=7, label="start")
    if goal is not None:
        ax.plot(goal.x, goal.y, "*", color="tab:purple", markersize=11, label="goal")
    xlo, xhi, ylo, yhi = extent
    if crop_margin_m is not None:
        pts = [np.array([[p.x, p.y]]) for p in (start, goal) if p is not None]
        if path is not None and len(path):
            pts.append(path[:, :2])
        if tree is not None:
            pts.append(np.stack([tree.x, tree.y], axis=1))
        if pts:
            allp = np.concatenate(pts)
            lo, hi = allp.min(axis=0) - crop_margin_m, allp.max(axis=0) + crop_margin_m
            if (hi - lo).prod() < 0.5 * (xhi - xlo) * (yhi - ylo):
                xlo, ylo = max(xlo, lo[0]), max(ylo, lo[1])
                xhi, yhi = min(xhi, hi[0]), min(yhi, hi[1])
    ax.set_xlim(xlo, xhi)
    ax.set_ylim(ylo, yhi)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    if title:
        ax.set_title(title, fontsize=9)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
