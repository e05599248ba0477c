"""The default world's people, end to end: ``ntuhr bringup --only sim faces`` shows real people
on billboards, and ``/faces`` names them, each where their billboard stands.

The truth is the world file's ``faces:`` list (who stands where); the faces node knows the
people only from its default ``gallery`` (other photos of them, read from ``$NTUHR_DATA``)."""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

import pytest

from ntuhr_bringup.config_schema import load_config, resolve_package_uri
from tests.helpers import spin_until

pytestmark = [pytest.mark.integration, pytest.mark.data, pytest.mark.timeout(300)]

NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]
WORLD = Path(resolve_package_uri("package://ntuhr_description/worlds/default.yaml"))
WINDOW_S = 15.0  # [s of sim time] of /faces looked at once everybody has been named


class FacesWatcher:
    """Every /faces message: (wall time, stamp [s], faces)."""

    def __init__(self, ctx) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from visualization_msgs.msg import MarkerArray

        from ntuhr_bringup.conversions import markers_to_faces
        from ntuhr_bringup.runtime import QOS_DEFAULT

        self._to_faces = markers_to_faces
        self.node = rclpy.create_node("faces_world_watcher", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.msgs: list[tuple[float, float, list]] = []
        self.node.create_subscription(MarkerArray, "/faces", self._on_faces, QOS_DEFAULT)

    def _on_faces(self, msg) -> None:
        stamp = msg.markers[0].header.stamp if msg.markers else None
        t = stamp.sec + 1e-9 * stamp.nanosec if stamp is not None else float("nan")
        self.msgs.append((time.monotonic(), t, self._to_faces(msg)))

    def named(self) -> set[str]:
        return {f.identity for _, _, faces in self.msgs for f in faces} - {"unknown"}

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def test_the_default_world_people_are_named_on_faces(processes, process_env, tmp_path, ros_context, shared_data):
    from ntuhr_description.world import read_world_faces
    from ntuhr_faces.face_model import default_model_path
    from ntuhr_faces.gallery import parse_gallery

    people = {f.name: f for f in read_world_faces(WORLD)}
    gallery = parse_gallery(load_config().nodes["faces"].parameters["gallery"])
    assert sorted(gallery.names) == sorted(people) and not gallery.absent
    shown = {Path(f.image.removeprefix("data://")).name for f in people.values()}
    assert not shown & {p.name for person in gallery.people for p in person.photos}, "held-out photos only"

    env = dict(process_env)
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")  # the gallery is enrolled afresh
    if "NTUHR_FACES_MODEL" not in os.environ and default_model_path().is_file():
        env["NTUHR_FACES_MODEL"] = str(default_model_path())  # the default model, not retrained
    t0 = time.monotonic()
    proc = processes.start(NTUHR + ["bringup", "--only", "sim", "faces", "--duration", "240"], env)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(line.rstrip()) for line in proc.stdout], daemon=True).start()
    watcher = FacesWatcher(ros_context)
    try:
        spin_until(watcher.ex, lambda: any("2/2 nodes up" in line for line in lines) or proc.poll() is not None,
                   120, "the bringup up")
        assert proc.poll() is None, "\n".join(lines[-40:])
        t_up = time.monotonic()
        try:
            spin_until(watcher.ex, lambda: watcher.named() >= set(people), 150, f"/faces naming {sorted(people)}")
        except AssertionError as exc:
            raise AssertionError(f"{exc}; named {watcher.named()}\n" + "\n".join(lines[-40:])) from None
        first = next(m for m in watcher.msgs if any(f.identity != "unknown" for f in m[2]))
        t_end = max(next(m[1] for m in watcher.msgs if any(f.identity == n for f in m[2])) for n in people)
        spin_until(watcher.ex, lambda: watcher.msgs[-1][1] > t_end + WINDOW_S, 120, f"{WINDOW_S} s more of /faces")
    finally:
        watcher.close()

    assert any("2 face billboards placed" in line for line in lines)
    assert any("gallery enrolled: caltech_" in line for line in lines), "\n".join(lines[-40:])
    # each named face stands where that person's billboard is: y > 0 is the left of the image
    window = [m for m in watcher.msgs if t_end <= m[1] <= t_end + WINDOW_S]
    named_right, named_wrong, reports = dict.fromkeys(people, 0), 0, 0
    for _, _, faces in window:
        for name, b in people.items():
            if any(f.identity == name and (f.box[0] + f.box[2] / 2 < 160) == (b.y > 0) and f.box[1] < 120
                   for f in faces):
                named_right[name] += 1
        for f in faces:
            if f.identity == "unknown":
                continue
            reports += 1
            b = people.get(f.identity)
            if b is None or (f.box[0] + f.box[2] / 2 < 160) != (b.y > 0):
                named_wrong += 1
    rates = {n: k / len(window) for n, k in named_right.items()}
    print(f"\nfaces world: first named face {first[0] - t_up:.1f} s after '2/2 nodes up' "
          f"({first[0] - t0:.1f} s after the start; sim time {first[1]:.2f} s); everybody named by sim "
          f"time {t_end:.2f} s; over the next {len(window)} frames named where they stand: "
          + ", ".join(f"{n} {r:.2f}" for n, r in sorted(rates.items()))
          + f"; wrong names {named_wrong} of {reports} named reports")
    assert named_wrong <= 0.02 * max(reports, 1), (named_wrong, reports)
    assert all(r >= 0.5 for r in rates.values()), rates
