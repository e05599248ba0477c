"""Writes the simulation worlds shipped with ntuhr as ROS map_server files (YAML + PGM).

    python -m ntuhr_description.worlds.generate

* ``default``: a 6 m x 6 m room around the start pose (0, 0, 0) with three textured boxes;
  the 1 m straight ahead of the robot is free (the bringup's first goal). Two photos of real
  people stand 1.3 m ahead, 0.45 m to either side, facing the start pose, where the head
  camera sees them from the start (``faces:``, photos of the shared data set
  ``data://faces/caltech101/Faces_easy``, read in place; see docs/faces.md).
* ``obstacle``: a 4 m x 3 m room with one box between the start and the goal (1.7, 0): the
  end-to-end test's world, where the robot must see the box with its cameras and walk round.

Every obstacle becomes a textured box in the simulation (``ntuhr_description.world``); the
stack is never given these maps: it builds its own from stereo depth.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ntuhr_common.maps import write_pgm

HERE = Path(__file__).resolve().parent
RES = 0.05


def _room(width_m: float, height_m: float, origin: tuple[float, float], boxes: list[tuple[float, float, float, float]]):
    """Occupancy image (row 0 = bottom) with walls on the border and the given boxes
    (xmin, ymin, xmax, ymax) [m]."""
    w, h = round(width_m / RES), round(height_m / RES)
    occ = np.zeros((h, w), bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    for x0, y0, x1, y1 in boxes:
        c0, c1 = round((x0 - origin[0]) / RES), round((x1 - origin[0]) / RES)
        r0, r1 = round((y0 - origin[1]) / RES), round((y1 - origin[1]) / RES)
        occ[r0:r1, c0:c1] = True
    return occ


def _faces_yaml(faces: list[tuple[str, str, float, float, float, float]]) -> str:
    """The ``faces:`` block of a world file: (name, image, x, y, z, width) each, facing the origin."""
    if not faces:
        return ""
    lines = ["# face billboards (ntuhr sim): the panel's centre x, y, z [m], the way the photo faces [rad],",
             "# its width [m] and who it shows (the truth tests compare /faces with)",
             "faces:"]
    for name, image, x, y, z, width in faces:
        yaw = math.atan2(-y, -x)  # towards the start pose
        lines.append(f"- {{name: {name}, image: {image}, x: {x}, y: {y}, z: {z}, yaw: {yaw:.4f}, width_m: {width}}}")
    return "\n".join(lines) + "\n"


def _write(name: str, occ: np.ndarray, origin: tuple[float, float], faces=()) -> None:
    img = np.where(occ, 0, 254).astype(np.uint8)[::-1]  # PGM row 0 is the top
    write_pgm(HERE / f"{name}.pgm", img)
    (HERE / f"{name}.yaml").write_text(
        f"image: {name}.pgm\nresolution: {RES}\norigin: [{origin[0]}, {origin[1]}, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n" + _faces_yaml(list(faces))
    )


WORLDS = {
    "default": (
        6.0,
        6.0,
        (-3.0, -3.0),
        [(1.8, -0.3, 2.1, 0.3), (0.6, 0.8, 0.9, 1.1), (-1.0, -1.2, -0.7, -0.9)],
    ),
    "obstacle": (4.0, 3.0, (-1.0, -1.5), [(0.75, -0.35, 1.05, 0.35)]),
}
#: face billboards per world: (name, image, x, y, z, width [m]). Two people of Caltech
#: Faces_easy 201-300 (photos the default face model never trained on; the photos of each were
#: checked by eye to show one person: 0215-0239 and 0286-0300), named by their first photo. The
#: gallery of the faces node (ntuhr_bringup/config/default.yaml) enrols them from their other photos.
CALTECH = "data://faces/caltech101/Faces_easy"
FACES = {
    "default": [
        ("caltech_215", f"{CALTECH}/image_0239.jpg", 1.3, 0.45, 0.18, 0.28),
        ("caltech_286", f"{CALTECH}/image_0289.jpg", 1.3, -0.45, 0.18, 0.28),
    ],
}


def main() -> None:
    for name, (w, h, origin, boxes) in WORLDS.items():
        _write(name, _room(w, h, origin, boxes), origin, FACES.get(name, ()))
        print(HERE / f"{name}.yaml")


if __name__ == "__main__":
    main()
