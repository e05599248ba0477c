"""``ntuhr plot BAG``: pictures of what a run did, drawn from its bag (no rclpy needed).

Writes up to three PNGs into the output folder:

* ``map_plan.png``: the last ``/map`` with the last ``/plan``, its ``/footsteps`` (sole
  rectangles, left blue, right orange), the robot's ``/odom`` trace (its estimate) and, when
  the bag has it, the simulator's ``/ground_truth/odom``;
* ``disparity_depth.png``: the left image, ``/disparity`` and ``/depth`` of one frame: the
  newest depth image (by header stamp; the newest disparity if there is no depth), with the
  disparity and the left image of the same stamp, or of the nearest stamp if none has it
  (the title names the stamps used);
* ``face_tracks.png``: the ``/faces`` boxes that name the most people (the latest such
  message; the latest one when nobody is named) on the left image of their stamp, and every
  track's box centre over time with the names it was given.

Messages are decoded with the ``rosbags`` Jazzy type store, so a bag from a real robot works
as well as one of ours.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ntuhr_bringup.bags import read_messages, typestore
from ntuhr_common.geometry import quaternion_to_yaw

PLOT_TOPICS = (
    "/map",
    "/plan",
    "/footsteps",
    "/odom",
    "/ground_truth/odom",
    "/goal_pose",
    "/disparity",
    "/depth",
    "/stereo/left/image_raw",
    "/faces",
)


def _image(msg) -> np.ndarray:
    enc = msg.encoding
    dtype, ch = {
        "rgb8": (np.uint8, 3),
        "bgr8": (np.uint8, 3),
        "mono8": (np.uint8, 1),
        "32FC1": (np.float32, 1),
        "16UC1": (np.uint16, 1),
    }[enc]
    itemsize = np.dtype(dtype).itemsize
    rows = np.frombuffer(bytes(msg.data), np.uint8).reshape(msg.height, msg.step)[:, : msg.width * ch * itemsize]
    arr = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<"))
    arr = arr.reshape(msg.height, msg.width, ch).astype(dtype)
    if enc == "bgr8":
        arr = arr[:, :, ::-1]
    return arr[:, :, 0] if ch == 1 else arr


def _stamp_ns(msg) -> int:
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def nearest_stamp(candidates: list[tuple[int, object]], stamp_ns: int) -> tuple[int, object] | None:
    """The (stamp, message) of ``candidates`` with ``stamp_ns`` exactly, else with the nearest
    stamp (the earlier one on a tie); None if there are none."""
    if not candidates:
        return None
    return min(candidates, key=lambda c: (abs(c[0] - stamp_ns), c[0]))


@dataclass(frozen=True)
class DepthFrame:
    """What ``disparity_depth.png`` shows: one message per panel (None: not in the bag), and
    their header stamps [ns]."""

    stamp_ns: int  # the reference: the newest /depth (or /disparity) stamp
    depth: object | None
    disparity: object | None
    disparity_stamp_ns: int | None
    left: object | None
    left_stamp_ns: int | None

    def title(self) -> str:
        def which(name: str, stamp: int | None) -> str:
            if stamp is None:
                return f"no {name}"
            if stamp == self.stamp_ns:
                return f"{name} same stamp"
            return f"{name} nearest stamp {_fmt_stamp(stamp)} ({(stamp - self.stamp_ns) / 1e6:+.1f} ms)"

        ref = "/depth" if self.depth is not None else "/disparity"
        parts = [f"{ref} stamp {_fmt_stamp(self.stamp_ns)}"]
        if self.depth is not None:
            parts.append(which("/disparity", self.disparity_stamp_ns))
        parts.append(which("left image", self.left_stamp_ns))
        return "; ".join(parts)


def _fmt_stamp(ns: int) -> str:
    return f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d} s"


class BagContent:
    """The latest (and, for tracks and odometry, every) message of the plotted topics."""

    def __init__(self, bag: Path, depth_at_s: float | None = None) -> None:
        """``depth_at_s``: draw the depth frame of that time [s since the bag's first message]
        (the newest one up to it) instead of the bag's newest."""
        ts = typestore()
        self.last: dict[str, object] = {}
        self.odom: list[tuple[float, float]] = []
        self.truth: list[tuple[float, float]] = []  # /ground_truth/odom, when the bag has it
        self.tracks: dict[int, list[tuple[int, float, float]]] = {}
        self.frames: list[tuple[int, object]] = []  # (receive time, left image), the latest 50
        self.best_faces = None  # the /faces message naming the most people (the latest of those)
        self.best_faces_score: tuple[int, int] = (-1, -1)
        self.best_faces_stamp: int | None = None
        self.best_faces_frame: tuple[int, object] | None = None  # (stamp, left image) nearest it
        self.names: dict[int, set[str]] = {}  # track id -> identities reported for it
        # (header stamp, message), the latest 50 received: candidates for the depth frame
        self.left_by_stamp: list[tuple[int, object]] = []
        self.disparities: list[tuple[int, object]] = []
        self.depths: list[tuple[int, object]] = []
        self.depth_left: list[tuple[int, object]] = []  # left images for the depth picture
        t_first: int | None = None
        for m in read_messages(bag, PLOT_TOPICS):
            t_first = m.t_ns if t_first is None else t_first
            for_depth = depth_at_s is None or m.t_ns - t_first <= depth_at_s * 1e9
            msg = ts.deserialize_cdr(m.data, m.msgtype)
            self.last[m.topic] = msg
            if m.topic == "/odom":
                p = msg.pose.pose.position
                self.odom.append((p.x, p.y))
            elif m.topic == "/ground_truth/odom":
                p = msg.pose.pose.position
                self.truth.append((p.x, p.y))
            elif m.topic == "/faces":
                boxes = [mk for mk in msg.markers if mk.action == 0 and len(mk.points) == 5]
                named = sum(_identity(mk) != "unknown" for mk in boxes)
                if (named, len(boxes)) >= self.best_faces_score and boxes:  # most people named, latest on a tie
                    self.best_faces, self.best_faces_score = msg, (named, len(boxes))
                    self.best_faces_stamp = _stamp_ns(boxes[0])
                    self.best_faces_frame = nearest_stamp(self.left_by_stamp, self.best_faces_stamp)
                for mk in boxes:
                    self.names.setdefault(mk.id, set()).add(_identity(mk))
                for mk in msg.markers:
                    if mk.action == 0 and len(mk.points) == 5:
                        xs = [p.x for p in mk.points[:4]]
                        ys = [p.y for p in mk.points[:4]]
                        self.tracks.setdefault(mk.id, []).append((m.t_ns, float(np.mean(xs)), float(np.mean(ys))))
            elif m.topic == "/stereo/left/image_raw":
                self.frames = (self.frames + [(m.t_ns, msg)])[-50:]
                stamp = _stamp_ns(msg)
                self.left_by_stamp = (self.left_by_stamp + [(stamp, msg)])[-50:]
                if for_depth:
                    self.depth_left = (self.depth_left + [(stamp, msg)])[-50:]
                if self.best_faces_stamp is not None:  # an image received after its /faces
                    best = self.best_faces_frame
                    if best is None or abs(stamp - self.best_faces_stamp) < abs(best[0] - self.best_faces_stamp):
                        self.best_faces_frame = (stamp, msg)
            elif m.topic == "/disparity" and for_depth:
                self.disparities = (self.disparities + [(_stamp_ns(msg), msg)])[-50:]
            elif m.topic == "/depth" and for_depth:
                self.depths = (self.depths + [(_stamp_ns(msg), msg)])[-50:]

    def depth_frame(self) -> DepthFrame | None:
        """The newest depth image by stamp, with the disparity and left image of its stamp
        (or the nearest stamps); the newest disparity when there is no depth."""
        ref_list = self.depths or self.disparities
        if not ref_list:
            return None
        stamp, ref = max(ref_list, key=lambda c: c[0])  # the newest frame, whatever order it came in
        depth = ref if self.depths else None
        if depth is not None:
            disp = nearest_stamp(self.disparities, stamp)
        else:
            disp = (stamp, ref)
        left = nearest_stamp(self.depth_left, stamp)
        return DepthFrame(
            stamp_ns=stamp,
            depth=depth,
            disparity=disp[1] if disp else None,
            disparity_stamp_ns=disp[0] if disp else None,
            left=left[1] if left else None,
            left_stamp_ns=left[0] if left else None,
        )

    def frame_near(self, t_ns: int):
        if not self.frames:
            return None
        return min(self.frames, key=lambda f: abs(f[0] - t_ns))[1]


def _plot_map(c: BagContent, out: Path, plt) -> Path | None:
    grid = c.last.get("/map")
    if grid is None:
        return None
    from matplotlib.patches import Polygon

    info = grid.info
    data = np.asarray(grid.data, dtype=np.int8).reshape(info.height, info.width)
    img = np.full(data.shape, 0.75)
    img[data == 0] = 1.0
    img[data >= 50] = 0.0
    x0, y0, res = info.origin.position.x, info.origin.position.y, info.resolution
    extent = (x0, x0 + info.width * res, y0, y0 + info.height * res)
    fig, ax = plt.subplots(figsize=(8, 8 * info.height / max(info.width, 1) + 0.5))
    ax.imshow(img, cmap="gray", origin="lower", extent=extent, vmin=0, vmax=1, interpolation="nearest")
    plan = c.last.get("/plan")
    if plan is not None and plan.poses:
        xy = np.array([[p.pose.position.x, p.pose.position.y] for p in plan.poses])
        ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:green", lw=1.5, label="/plan")
    steps = c.last.get("/footsteps")
    n_steps = 0
    if steps is not None:
        for mk in steps.markers:
            if mk.action != 0:
                continue
            n_steps += 1
            o = mk.pose.orientation
            yaw = quaternion_to_yaw((o.x, o.y, o.z, o.w))
            hl, hw = mk.scale.x / 2, mk.scale.y / 2
            cs, sn = math.cos(yaw), math.sin(yaw)
            corners = [(mk.pose.position.x + cs * dx - sn * dy, mk.pose.position.y + sn * dx + cs * dy) for dx, dy in ((hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw))]
            color = "tab:blue" if mk.ns == "left" else "tab:orange"
            ax.add_patch(Polygon(corners, closed=True, fc=color, ec="k", lw=0.3, alpha=0.8))
    if c.odom:
        o = np.array(c.odom)
        ax.plot(o[:, 0], o[:, 1], ":", color="tab:red", lw=1.2, label="/odom (estimate)")
    if c.truth:
        g = np.array(c.truth)
        ax.plot(g[:, 0], g[:, 1], "-", color="tab:green", lw=0.8, alpha=0.7, label="/ground_truth/odom")
    goal = c.last.get("/goal_pose")
    if goal is not None:
        ax.plot(goal.pose.position.x, goal.pose.position.y, "*", color="gold", ms=14, mec="k", label="goal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"/map {info.width}x{info.height} @ {res:.3f} m, {n_steps} footsteps")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8)
    ax.set_aspect("equal")
    path = out / "map_plan.png"
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _plot_depth(c: BagContent, out: Path, plt) -> Path | None:
    frame = c.depth_frame()
    if frame is None:
        return None
    panels = []
    if frame.left is not None:
        panels.append(("left image", _image(frame.left), None))
    if frame.disparity is not None:
        d = frame.disparity
        disp = _image(d.image).astype(np.float32)
        disp[disp < d.min_disparity] = np.nan
        panels.append((f"/disparity [px] ({d.min_disparity:.0f}-{d.max_disparity:.0f})", disp, "viridis"))
    if frame.depth is not None:
        panels.append(("/depth [m]", _image(frame.depth), "magma_r"))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.9))
    fig.suptitle(frame.title(), fontsize=9, wrap=True)
    axes = np.atleast_1d(axes)
    for ax, (title, img, cmap) in zip(axes, panels, strict=True):
        im = ax.imshow(img, cmap=cmap)
        if cmap:
            fig.colorbar(im, ax=ax, fraction=0.046)
        ax.set_title(title)
        ax.axis("off")
    path = out / "disparity_depth.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _identity(marker) -> str:
    return marker.text.split(";")[0].removeprefix("identity=")


def _plot_faces(c: BagContent, out: Path, plt) -> Path | None:
    faces = c.best_faces
    if faces is None and not c.tracks:
        return None
    from matplotlib.patches import Rectangle

    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4))
    boxes = [mk for mk in (faces.markers if faces is not None else []) if mk.action == 0]
    title = "/faces naming the most people" if c.best_faces_score[0] > 0 else "/faces with the most faces"
    if boxes:  # the image the boxes were found in: the left image of their header stamp
        stamp = _stamp_ns(boxes[0])
        near = c.best_faces_frame
        frame = near[1] if near else None
        if near is not None and near[0] != stamp:
            title += f" (left image {(near[0] - stamp) / 1e6:+.1f} ms from their stamp)"
    else:
        frame = c.frame_near(max((pts[-1][0] for pts in c.tracks.values()), default=0))
    if frame is not None:
        ax0.imshow(_image(frame))
    if faces is not None:
        for mk in faces.markers:
            if mk.action != 0 or len(mk.points) != 5:
                continue
            xs = [p.x for p in mk.points[:4]]
            ys = [p.y for p in mk.points[:4]]
            ax0.add_patch(Rectangle((min(xs), min(ys)), max(xs) - min(xs), max(ys) - min(ys), fill=False, ec="lime", lw=1.5))
            label = _identity(mk)
            ax0.text(min(xs), min(ys) - 2, f"#{mk.id} {label}", color="lime", fontsize=8)
    ax0.set_title(title, fontsize=9)
    ax0.axis("off")
    for tid, pts in sorted(c.tracks.items()):
        arr = np.array(pts)
        names = sorted(c.names.get(tid, set()) - {"unknown"}) or ["unknown"]
        ax1.plot((arr[:, 0] - arr[0, 0]) / 1e9 if len(arr) else [], arr[:, 1], label=f"track {tid}: {', '.join(names)}")
    ax1.set_xlabel("time since first sighting [s]")
    ax1.set_ylabel("box centre x [px]")
    ax1.set_title(f"{len(c.tracks)} face tracks")
    if c.tracks:
        ax1.legend(fontsize=7)
    path = out / "face_tracks.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_bag(bag: Path, out_dir: Path, depth_at_s: float | None = None) -> list[Path]:
    """Draw every picture the bag has data for; return the files written. ``depth_at_s``:
    the depth picture's time [s since the bag's first message] (default: its newest frame)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    content = BagContent(Path(bag), depth_at_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [p for p in (_plot_map(content, out_dir, plt), _plot_depth(content, out_dir, plt), _plot_faces(content, out_dir, plt)) if p]
    return written
