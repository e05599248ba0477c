"""``ntuhr plot BAG --scene``: the robot model in its map with the footsteps and the point
cloud, drawn in 3-D from the topics the Foxglove bridge serves (no rclpy, no GUI).

What a Foxglove 3D panel (or RViz) shows, put together the same way, from a bag:

* the robot: every link's visual shapes from ``/robot_description`` (the URDF), placed by
  chaining ``/tf_static`` (fixed joints, map -> odom) and ``/tf`` (odom -> base_link and every
  movable joint) at one instant, as a tf listener would;
* ``/map`` (occupied cells, on the floor), ``/footsteps`` (the sole rectangles, left blue,
  right orange) and ``/points`` (the stereo point cloud in its optical frame, put into
  ``map`` through the same tree, coloured by its rgb field), each the latest one up to that
  instant;
* ``/odom``: the trace of the base up to then.

The instant is that of the last ``/points`` message (or ``at_s`` seconds into the bag). A
shape other than a box, cylinder or sphere (a mesh) is drawn as its bounding box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ntuhr_bringup.bags import read_messages, typestore

SCENE_TOPICS = ("/tf", "/tf_static", "/robot_description", "/map", "/footsteps", "/points", "/odom")
#: at most this many points of the cloud are drawn (an even subsample)
MAX_POINTS = 6000


def _stamp_ns(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _matrix(translation, rotation) -> np.ndarray:
    x, y, z, w = rotation.x, rotation.y, rotation.z, rotation.w
    T = np.eye(4)
    T[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    T[:3, 3] = translation.x, translation.y, translation.z
    return T


@dataclass
class Scene:
    """What the picture shows: frames resolved in ``map`` at ``stamp_ns``, and counts."""

    stamp_ns: int
    links: dict[str, np.ndarray] = field(default_factory=dict)  # link -> (4, 4) in map
    boxes_drawn: int = 0
    footsteps: int = 0
    points: int = 0
    occupied_cells: int = 0


class _Tree:
    """Transforms by child frame: the static ones, and each moving frame's history."""

    def __init__(self) -> None:
        self.static: dict[str, tuple[str, np.ndarray]] = {}
        self.moving: dict[str, list[tuple[int, str, np.ndarray]]] = {}

    def add(self, msg, static: bool) -> None:
        for t in msg.transforms:
            T = _matrix(t.transform.translation, t.transform.rotation)
            if static:
                self.static[t.child_frame_id] = (t.header.frame_id, T)
            else:
                self.moving.setdefault(t.child_frame_id, []).append((_stamp_ns(t.header), t.header.frame_id, T))

    def parent(self, child: str, stamp_ns: int) -> tuple[str, np.ndarray] | None:
        if child in self.static:
            return self.static[child]
        hist = self.moving.get(child)
        if not hist:
            return None
        best = None
        for s, p, T in hist:  # the latest at or before the stamp, else the first after it
            if s <= stamp_ns and (best is None or s >= best[0]):
                best = (s, p, T)
        if best is None:
            best = min(hist, key=lambda h: h[0])
        return best[1], best[2]

    def in_frame(self, frame: str, root: str, stamp_ns: int) -> np.ndarray | None:
        T = np.eye(4)
        seen = set()
        while frame != root:
            if frame in seen:
                return None
            seen.add(frame)
            up = self.parent(frame, stamp_ns)
            if up is None:
                return None
            frame, Tp = up
            T = Tp @ T
        return T


def _box_faces(T: np.ndarray, half: np.ndarray) -> list[np.ndarray]:
    """The 6 faces (4 corners each, in map) of a box of half-sizes ``half`` at pose ``T``."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    c = (signs * half) @ T[:3, :3].T + T[:3, 3]
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [c[list(f)] for f in idx]


def _cloud(msg) -> tuple[np.ndarray, np.ndarray | None]:
    """(N, 3) points and (N, 3) rgb in 0..1 (None without an rgb field) of a PointCloud2."""
    fields = {f.name: f for f in msg.fields}
    if not all(k in fields for k in "xyz"):
        return np.zeros((0, 3)), None
    n = int(msg.width) * int(msg.height)
    step = int(msg.point_step)
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)[: n * step].reshape(n, step)
    endian = ">" if msg.is_bigendian else "<"

    def column(name: str, dtype: str) -> np.ndarray:
        off = int(fields[name].offset)
        return raw[:, off:off + 4].copy().view(endian + dtype).ravel()

    pts = np.stack([column(k, "f4") for k in "xyz"], axis=1).astype(float)
    rgb = None
    if "rgb" in fields:
        packed = column("rgb", "u4")
        rgb = np.stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255], axis=1) / 255.0
    keep = np.all(np.isfinite(pts), axis=1)
    return pts[keep], (rgb[keep] if rgb is not None else None)


def plot_scene(bag: Path | str, out: Path | str, at_s: float | None = None) -> Scene:
    """Draw the scene of ``bag`` into the PNG ``out``; returns what was drawn.

    Raises ValueError when the bag has no ``/robot_description`` or no transforms placing
    the robot in ``map``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from ntuhr_description.robot_model import RobotModel

    ts = typestore()
    tree = _Tree()
    timed: dict[str, list[tuple[int, object]]] = {"/map": [], "/footsteps": [], "/points": []}
    urdf = None
    odom: list[tuple[int, float, float, float]] = []
    t_first = None
    for m in read_messages(bag, SCENE_TOPICS):
        t_first = m.t_ns if t_first is None else t_first
        if at_s is not None and m.t_ns - t_first > at_s * 1e9 and m.topic not in ("/tf_static", "/robot_description"):
            continue
        msg = ts.deserialize_cdr(m.data, m.msgtype)
        if m.topic == "/robot_description":
            urdf = msg.data
        elif m.topic in ("/tf", "/tf_static"):
            tree.add(msg, m.topic == "/tf_static")
        elif m.topic == "/odom":
            p = msg.pose.pose.position
            odom.append((_stamp_ns(msg.header), p.x, p.y, p.z))
        else:
            timed[m.topic].append((m.t_ns, msg))
    if urdf is None:
        raise ValueError(f"{bag} has no /robot_description: nothing to draw the robot from")
    if timed["/points"]:
        t_bag, cloud = timed["/points"][-1]
        stamp = _stamp_ns(cloud.header)
    elif tree.moving.get("base_link"):
        t_bag, cloud = None, None
        stamp = max(s for s, _, _ in tree.moving["base_link"])
    else:
        raise ValueError(f"{bag} has no /tf for base_link: the robot cannot be placed")

    def latest(topic: str):
        """The last message of ``topic`` received up to the cloud (any, without a cloud)."""
        msgs = [msg for t, msg in timed[topic] if t_bag is None or t <= t_bag]
        return msgs[-1] if msgs else None

    model = RobotModel(urdf)
    scene = Scene(stamp_ns=stamp)
    for name in model.links:
        T = tree.in_frame(name, "map", stamp)
        if T is not None:
            scene.links[name] = T
    if not scene.links:
        raise ValueError(f"{bag}: no link of the robot is connected to map by /tf and /tf_static")

    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    faces, colours = [], []
    for name, T in scene.links.items():
        for g in model.links[name].visuals:
            if g.kind == "box":
                half = np.array(g.size) / 2
            elif g.kind == "cylinder":
                half = np.array([g.size[0], g.size[0], g.size[1] / 2])
            elif g.kind == "sphere":
                half = np.full(3, g.size[0])
            else:
                c = g.corners()
                half = (c.max(axis=0) - c.min(axis=0)) / 2
            for f in _box_faces(T @ g.origin, half):
                faces.append(f)
                colours.append((0.55, 0.58, 0.65, 1.0))
            scene.boxes_drawn += 1
    base = scene.links.get("base_link", next(iter(scene.links.values())))
    centre = base[:3, 3]
    # what is shown: a region around the robot and its footsteps
    lo, hi = centre[:2] - 0.8, centre[:2] + 0.8
    steps = latest("/footsteps")
    for mk in (steps.markers if steps is not None else []):
        if mk.action != 0:
            continue
        yaw = 2 * math.atan2(mk.pose.orientation.z, mk.pose.orientation.w)
        hl, hw = mk.scale.x / 2, mk.scale.y / 2
        cs, sn = math.cos(yaw), math.sin(yaw)
        x, y = mk.pose.position.x, mk.pose.position.y
        corners = np.array([(x + cs * dx - sn * dy, y + sn * dx + cs * dy, 0.001)
                            for dx, dy in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))])
        faces.append(corners)
        colours.append((0.12, 0.47, 0.71, 0.6) if mk.ns == "left" else (1.0, 0.5, 0.05, 0.6))
        lo, hi = np.minimum(lo, corners[:, :2].min(axis=0) - 0.1), np.maximum(hi, corners[:, :2].max(axis=0) + 0.1)
        scene.footsteps += 1
    g = latest("/map")
    if g is not None:
        info = g.info
        data = np.asarray(g.data, dtype=np.int16).reshape(info.height, info.width)
        res, x0, y0 = info.resolution, info.origin.position.x, info.origin.position.y
        rows, cols = np.nonzero(data >= 50)
        cx, cy = x0 + (cols + 0.5) * res, y0 + (rows + 0.5) * res
        near = (cx > lo[0] - 0.5) & (cx < hi[0] + 0.5) & (cy > lo[1] - 0.5) & (cy < hi[1] + 0.5)
        for x, y in zip(cx[near], cy[near], strict=True):
            faces.append(np.array([(x - res / 2, y - res / 2, 0.0), (x + res / 2, y - res / 2, 0.0),
                                   (x + res / 2, y + res / 2, 0.0), (x - res / 2, y + res / 2, 0.0)]))
            colours.append((0.15, 0.15, 0.15, 0.9))
        scene.occupied_cells = int(near.sum())
    ax.add_collection3d(Poly3DCollection(faces, facecolors=colours, edgecolors=(0.2, 0.2, 0.2, 0.3), linewidths=0.3))
    if cloud is not None:
        T = tree.in_frame(cloud.header.frame_id, "map", stamp)
        pts, rgb = _cloud(cloud)
        if T is not None and len(pts):
            every = max(1, len(pts) // MAX_POINTS)
            pts, rgb = pts[::every], (rgb[::every] if rgb is not None else None)
            p = pts @ T[:3, :3].T + T[:3, 3]
            # what lies in the drawn region (matplotlib's 3-D axes do not clip)
            span = float(max(hi - lo))
            mid = (lo + hi) / 2
            inside = np.all(np.abs(p[:, :2] - mid) <= span / 2, axis=1) & (p[:, 2] >= 0) & (p[:, 2] <= span * 0.6)
            p, rgb = p[inside], (rgb[inside] if rgb is not None else None)
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.6, c=rgb if rgb is not None else "tab:green", depthshade=False)
            scene.points = int(len(p))
    if odom:
        o = np.array([(x, y, z) for s, x, y, z in odom if s <= stamp] or [(x, y, z) for _, x, y, z in odom[:1]])
        ax.plot(o[:, 0], o[:, 1], np.zeros(len(o)) + 0.002, "-", color="tab:red", lw=1.0, label="/odom")
    span = float(max(hi - lo))
    mid = (lo + hi) / 2
    ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
    ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
    ax.set_zlim(0.0, span * 0.6)
    ax.set_box_aspect((1, 1, 0.6))
    ax.view_init(elev=28, azim=-125)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"the robot from /tf + /robot_description, /map, /footsteps ({scene.footsteps}), "
                 f"/points ({scene.points}) at {stamp * 1e-9:.2f} s", fontsize=9)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return scene
