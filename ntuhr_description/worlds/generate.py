"""Writes the simulation worlds shipped with ntuhr as ROS map_server files (YAML + PGM).

    python -m ntuhr_description.worlds.generate

* ``default``: a 6 m x 6 m room around the start pose (0, 0, 0) with three textured boxes;
  the 1 m straight ahead of the robot is free (the bringup's first goal).
* ``obstacle``: a 4 m x 3 m room with one box between the start and the goal (1.7, 0): the
  end-to-end test's world, where the robot must see the box with its cameras and walk round.

Every obstacle becomes a textured box in the simulation (``ntuhr_description.world``); the
stack is never given these maps: it builds its own from stereo depth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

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


def _write(name: str, occ: np.ndarray, origin: tuple[float, float]) -> None:
    img = np.where(occ, 0, 254).astype(np.uint8)[::-1]  # PGM row 0 is the top
    h, w = img.shape
    (HERE / f"{name}.pgm").write_bytes(f"P5\n{w} {h}\n255\n".encode() + img.tobytes())
    (HERE / f"{name}.yaml").write_text(
        f"image: {name}.pgm\nresolution: {RES}\norigin: [{origin[0]}, {origin[1]}, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n"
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


def main() -> None:
    for name, (w, h, origin, boxes) in WORLDS.items():
        _write(name, _room(w, h, origin, boxes), origin)
        print(HERE / f"{name}.yaml")


if __name__ == "__main__":
    main()
