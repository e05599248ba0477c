"""``ntuhr describe``: the robot models' facts, Table 5 of the NTUHR report, read from the URDFs.

Examples::

    ntuhr describe                      # NTUHR-I vs NTUHR-II side by side
    ntuhr describe --json               # the same, machine-readable
    ntuhr describe --urdf ntuhr2        # one model, its joint table; the URDF path last
    ntuhr describe --urdf my_robot.urdf --json

Every figure is computed from the URDF files (heights from the shapes' extents in the zero
pose, masses summed over links, DOF counted over joints), never typed in.

Exit codes: 0 success, 2 bad input (an unknown model name, an unreadable URDF).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from ntuhr_bringup.cli import CliError

TABLE_MODELS = ("ntuhr1", "ntuhr2")

# (label, key, formatter) rows of the comparison table
_ROWS: tuple[tuple[str, str, Any], ...] = (
    ("height", "height_m", lambda v: f"{v * 1000:.0f} mm"),
    ("weight", "mass_kg", lambda v: f"{v:.2f} kg"),
    ("DOF (total)", "dof", str),
    ("  legs", "dof_legs", str),
    ("  arms", "dof_arms", str),
    ("  waist", "dof_waist", str),
    ("  neck", "dof_neck", str),
    ("thigh / shank", "segments", str),
    ("thigh = shank", "equal_segments", lambda v: "yes" if v else "no"),
    ("pitch axes in line", "pitch_axes", str),
    ("leg IK", "leg_ik", str),
    ("knee range", "knee_range_deg", str),
    ("leg (hip to sole)", "leg_length_m", lambda v: f"{v * 1000:.0f} mm"),
    ("hip width", "hip_width_m", lambda v: f"{v * 1000:.0f} mm"),
    ("sole", "sole_mm", str),
    ("stereo baseline", "camera_baseline_m", lambda v: "-" if not math.isfinite(v) else f"{v * 1000:.0f} mm"),
    ("servo torque / speed", "servo", str),
)


def _facts(name: str) -> dict[str, Any]:
    from ntuhr_description.errors import URDFError
    from ntuhr_description.robot_model import load_model

    try:
        model = load_model(name)
    except URDFError as exc:
        raise CliError(str(exc)) from None
    d = model.dimensions
    out: dict[str, Any] = d.to_dict()
    for part in ("legs", "arms", "waist", "neck"):
        out[f"dof_{part}"] = d.dof_per_part.get(part, 0)
    out["segments"] = f"{d.thigh_m * 1000:.0f} / {d.shank_m * 1000:.0f} mm"
    out["equal_segments"] = bool(abs(d.thigh_m - d.shank_m) < 1e-6)
    out["pitch_axes"] = "yes" if d.pitch_axes_aligned else f"no ({d.pitch_axis_offset_m * 1000:.0f} mm apart)"
    out["leg_ik"] = "closed form" if all(model.leg(s).closed_form for s in ("left", "right")) else "numeric"
    lo, hi = d.knee_range_rad
    out["knee_range_deg"] = f"{math.degrees(lo):.0f}..{math.degrees(hi):.0f} deg"
    out["sole_mm"] = " x ".join(f"{v * 1000:.0f}" for v in d.sole_size_m) + " mm"
    out["servo"] = f"{d.max_effort_nm:.1f} N m, {d.max_velocity_rad_s:.1f} rad/s"
    out["urdf"] = str(model.path)
    out["joints"] = [
        {"name": n, "axis": model.joints[n].axis.round(6).tolist(),
         "lower": float(model.joints[n].lower), "upper": float(model.joints[n].upper),
         "effort": float(model.joints[n].effort), "velocity": float(model.joints[n].velocity)}
        for n in model.joint_names
    ]
    return out


def _table(facts: list[dict[str, Any]]) -> str:
    header = ["", *(f["long_name"] for f in facts)]
    rows = [header] + [[label, *(fmt(f[key]) for f in facts)] for label, key, fmt in _ROWS]
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _joint_table(f: dict[str, Any]) -> str:
    lines = [f"{'joint':<18} {'axis':<9} {'lower':>7} {'upper':>7}  [rad]"]
    names = {(1.0, 0.0, 0.0): "x (roll)", (0.0, 1.0, 0.0): "y (pitch)", (0.0, 0.0, 1.0): "z (yaw)"}
    for j in f["joints"]:
        axis = names.get(tuple(j["axis"]), str(j["axis"]))
        lines.append(f"{j['name']:<18} {axis:<9} {j['lower']:>7.2f} {j['upper']:>7.2f}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.urdf:
        f = _facts(args.urdf)
        if args.json:
            print(json.dumps(f, indent=2))
            return 0
        print(_table([f]))
        print()
        print(_joint_table(f))
        print()
        print(f["urdf"])  # last line: the installed URDF path (for scripts)
        return 0
    facts = [_facts(n) for n in TABLE_MODELS]
    if args.json:
        for f in facts:
            f.pop("joints")
        print(json.dumps({"models": facts}, indent=2))
        return 0
    print("Table 5 (NTUHR report, section 5), computed from the URDF files:")
    print()
    print(_table(facts))
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "describe",
        help="the robot models: Table 5 (NTUHR-I vs NTUHR-II), joint tables, URDF paths",
        description="Describe the robot models from their URDF files (Table 5 of the report). "
        "With --urdf NAME, one model with its joint table; the installed URDF path is "
        "printed on the last line.",
    )
    p.add_argument("--urdf", metavar="NAME",
                   help="one model: an installed name (ntuhr2, ntuhr1) or a .urdf path")
    p.add_argument("--json", action="store_true", help="print JSON on stdout")
    p.set_defaults(func=run)
