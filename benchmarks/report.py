"""The report's methods beside our adaptations, for docs/report.md (the planning rows come
from benchmarks/planning.py's Figure 5 run, benchmarks/results/planning_fig5.json).

    python benchmarks/report.py

* the leg limits of NTUHR-II and NTUHR-I from their URDFs (ntuhr_planning.controls) and the
  control sets with the footsteps each control is cut into;
* the footstep generators on hand-made paths (steps per metre), and a plan of each walked
  in the PyBullet simulation;
* the vertical-offset estimate (report Fig. 11) with and without rejecting ambiguous blocks,
  on the shared Middlebury pairs shifted by a known offset;
* triangulation with unequal principal points: the depth of the old and the fixed formula
  against the projected point.

Deterministic except for timings; writes benchmarks/results/report.json.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit  # noqa: E402

from ntuhr_bringup.datapath import data_dir  # noqa: E402


def leg_and_controls() -> dict[str, Any]:
    from ntuhr_planning.controls import controls_table, leg_limits

    legs = {r: leg_limits(r).__dict__ for r in ("ntuhr2", "ntuhr1")}
    return {"leg_limits": legs, "controls": controls_table()}


def footsteps_on_hand_paths() -> dict[str, Any]:
    from ntuhr_description.feet import FootstepLimits
    from ntuhr_planning.footsteps import generate_footsteps

    def arcs(n: int, step_m: float, turn_rad: float) -> np.ndarray:
        yaw = turn_rad * np.arange(n + 1)
        mid = (yaw[:-1] + yaw[1:]) / 2
        xy = np.vstack([[0.0, 0.0], np.cumsum(step_m * np.stack([np.cos(mid), np.sin(mid)], axis=1), axis=0)])
        return np.column_stack([xy, yaw])

    paths = {
        "1 m straight, one segment": np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
        "1.2 m of 0.12 m strides": arcs(10, 0.12, 0.0),
        "1 m of 2 cm segments": arcs(50, 0.02, 0.0),
        "0.84 m of pi/6 arcs (0.084 m)": arcs(10, 0.084 * math.sin(math.pi / 12) / (math.pi / 12), math.pi / 6),
    }
    out: dict[str, Any] = {}
    for name, path in paths.items():
        length = float(np.hypot(*np.diff(path[:, :2], axis=0).T).sum())
        row = {}
        for mode, limits in (("adapted", FootstepLimits()), ("report", FootstepLimits.report())):
            steps = generate_footsteps(path, limits)
            row[mode] = {"footsteps": len(steps), "per_m": round(len(steps) / length, 2)}
        out[name] = row
    return out


WALKS = {  # (start, goal) [m, m, rad] on an open 2 m x 1 m floor
    "a curve to the left": ((0.3, 0.5, 0.0), (1.3, 0.8, 0.8)),
    "1.2 m straight": ((0.3, 0.5, 0.0), (1.5, 0.5, 0.0)),
}


def walks_in_sim(tmp: Path) -> dict[str, Any]:
    """Plan with each footstep generator (`ntuhr plan --footsteps`) and walk the plan in the
    PyBullet simulation (`ntuhr sim walk --footsteps`, closed loop), as a user would."""
    import contextlib
    import io
    import json

    from ntuhr_bringup.cli import main as cli

    floor = tmp / "floor.map"
    floor.write_text("\n".join(["type octile", "height 20", "width 40", "map"] + ["." * 40] * 20) + "\n")
    out: dict[str, Any] = {}
    for name, (start, goal) in WALKS.items():
        row = {}
        for mode in ("adapted", "report"):
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                code = cli(["plan", "--map", str(floor), "--resolution", "0.05", "--start", ",".join(map(str, start)),
                            "--goal", ",".join(map(str, goal)), "--footsteps", mode, "--seed", "2", "--json"])
            plan = json.loads(buf.getvalue())
            if code != 0:
                row[mode] = {"planned": False, "error": plan["error"]}
                continue
            steps_file = tmp / f"steps_{mode}.json"
            steps_file.write_text(json.dumps({"start": plan["path"][0], "footsteps": plan["footsteps"]}))
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                code = cli(["sim", "walk", "--footsteps", str(steps_file), "--json"])
            walk = json.loads(buf.getvalue())
            row[mode] = {"planned": True, "path_length_m": plan["path_length_m"], "footsteps": len(plan["footsteps"]),
                         "fell": walk["fell"], "landing_error_mm": walk["landing_error_mm"],
                         "final_error_m": walk["final_error_m"], "walk_sim_time_s": walk["sim_time_s"]}
        out[name] = row
    return out


def rectify_ambiguity(shift_px: float = 2.0) -> dict[str, Any]:
    import cv2

    from ntuhr_vision.rectify import OffsetConfig, estimate_vertical_offset, shift_vertical

    out: dict[str, Any] = {"true_offset_px": shift_px}
    root = data_dir() / "stereo"
    for name in ("tsukuba", "venus", "motorcycle"):
        folder = root / name
        if not (folder / "left.png").exists():
            out[name] = {"skipped": f"{folder} missing"}
            continue
        left = cv2.cvtColor(cv2.imread(str(folder / "left.png")), cv2.COLOR_BGR2RGB)
        right = cv2.cvtColor(cv2.imread(str(folder / "right.png")), cv2.COLOR_BGR2RGB)
        right = shift_vertical(right, -shift_px)  # right row = left row + shift
        row = {}
        for label, ratio in (("reject_ambiguous", OffsetConfig().ambiguity_ratio), ("keep_all", 1.0)):
            t0 = time.perf_counter()
            est = estimate_vertical_offset(left, right, OffsetConfig(ambiguity_ratio=ratio))
            row[label] = {"offset_px": round(est.offset_px, 3), "error_px": round(abs(est.offset_px - shift_px), 3),
                          "spread_px": round(est.spread_px, 3), "blocks": est.blocks,
                          "time_ms": round((time.perf_counter() - t0) * 1e3, 1)}
        out[name] = row
    return out


def triangulation() -> dict[str, Any]:
    from ntuhr_vision.depth import StereoCamera

    f, b, cx_l, cx_r = 277.13, 0.06, 159.5, 165.0
    p_l = np.array([[f, 0, cx_l, 0], [0, f, 119.5, 0], [0, 0, 1, 0]])
    p_r = np.array([[f, 0, cx_r, -f * b], [0, f, 119.5, 0], [0, 0, 1, 0]])
    cam = StereoCamera.from_projections(p_l, p_r, 320, 240)
    rows = []
    for z in (0.4, 1.0, 2.0):
        pt = np.array([0.05, 0.0, z, 1.0])
        d = (p_l @ pt)[0] / z - (p_r @ pt)[0] / z
        old = f * b / (d + (cx_l - cx_r))
        rows.append({"true_depth_m": z, "fixed_depth_m": round(cam.depth_of(d), 6), "old_formula_depth_m": round(old, 4)})
    return {"cx_left": cx_l, "cx_right": cx_r, "points": rows}


def main() -> int:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        walks = walks_in_sim(Path(tmp))
    result = {
        "benchmark": "report",
        "legs": leg_and_controls(),
        "footsteps_hand_paths": footsteps_on_hand_paths(),
        "footsteps_walked_in_sim": walks,
        "rectify_vertical_offset": rectify_ambiguity(),
        "triangulation_unequal_principal_points": triangulation(),
        "reference": "the adapted default beside each report method, same inputs, same run",
    }
    emit(result, name="report")
    return 0


if __name__ == "__main__":
    sys.exit(main())
