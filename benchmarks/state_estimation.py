"""State estimation benchmark: odometry drift on a tour, and walking closed on the estimate.

Both in the PyBullet simulation (the simulation node's physics: 1 kHz, 30 solver iterations),
with the simulation node's default sensors (seeded gyro/accelerometer noise and bias, 12-bit
encoders, sole force noise), scored against the simulator's ground truth.

* ``odometry``: a tour of about 4 m (straight, a left arc, straight, a right arc, straight,
  0.06 m steps at 0.4 s), walked closed on the estimate. Drift of the estimator's
  ``base_link`` pose against the truth, both taken relative to their start pose: final and
  worst position error as a percentage of the distance walked (targets <= 2 %) and heading
  error per metre walked (target <= 2 deg/m). Reference in the same run, on the same sensor
  samples: the same leg odometry with the attitude from the gyro alone (no stance-foot or
  accelerometer correction, no bias estimate). Plotted: both traces and the truth, and the
  errors along the way.
* ``walking``: 20 steps of 0.06 m at 0.4 s, straight, with each foot-placement feedback:
  ``estimated`` (the default), ``open_loop`` and ``ground_truth`` (the simulator's true sole
  poses: a reference only a simulation has). Mean / max landing error against the plan,
  measured on the true soles. Targets: estimated <= 3 mm mean, no fall.

The walks are deterministic for a given sensor seed (``--seeds`` repeats with other seeds).

Usage: ``python benchmarks/state_estimation.py [--seeds 0 1 2] [--out DIR] [--quick]``
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit, out_dir, summary  # noqa: E402

from ntuhr_description.estimation import EstimatorConfig, StateEstimator, pose_error  # noqa: E402
from ntuhr_description.sensors import SensorConfig  # noqa: E402
from ntuhr_description.sim_cli import walk_in_sim  # noqa: E402
from ntuhr_description.walker import SimWalker, WorldSpec, build_simulation  # noqa: E402
from ntuhr_description.walking import WalkingController, scripted_footsteps  # noqa: E402

SPEC = WorldSpec(sim_kwargs={"solver_iterations": 30})
#: (steps, length [m], turn per step [rad]) of the tour's legs
TOUR = ((16, 0.06, 0.0), (10, 0.06, 0.1), (12, 0.06, 0.0), (10, 0.06, -0.1), (16, 0.06, 0.0))
QUICK_TOUR = ((8, 0.06, 0.0), (6, 0.06, 0.1), (8, 0.06, 0.0))


def _relative(T0: np.ndarray, T: np.ndarray) -> np.ndarray:
    return np.linalg.inv(T0) @ T


def odometry_tour(seed: int, tour=TOUR) -> dict:
    sim = build_simulation(SPEC)
    try:
        ctrl = WalkingController(sim.model)
        walker = SimWalker(sim, ctrl, feedback="estimated", sensors=SensorConfig(seed=seed))
        sim.step(200)
        gyro_only = StateEstimator(sim.model, EstimatorConfig(leg_gain=0.0, tilt_gain=0.0, bias_gain=0.0,
                                                              tilt_bias_gain=0.0),
                                   start=walker.estimator._start)  # noqa: SLF001 - the same start
        walker.tick()
        r = walker.reading
        gyro_only.update(r.time_s, r.imu.angular_velocity, r.imu.linear_acceleration, r.q,
                         {s: float(w.force[2]) for s, w in r.wrenches.items()})
        T0_true, T0_est, T0_ref = sim.base_pose(), walker.estimate.base_pose, gyro_only.estimate().base_pose
        trace = {"truth": [], "estimate": [], "gyro_only": [], "walked_m": []}
        # the distance walked: the path of the true soles' mid-point (the base sways sideways)
        def feet_mid() -> np.ndarray:
            return 0.5 * sum(sim.link_pose(sim.model.leg(s).sole_link)[:2, 3] for s in ("left", "right"))

        walked, last_xy, fell = 0.0, feet_mid(), False
        t0 = time.perf_counter()
        for n, length, turn in tour:
            ctrl.walk(scripted_footsteps(ctrl.feet, n, length_m=length, turn_rad=turn))
            k = 0
            while ctrl.walking:
                walker.tick()
                r = walker.reading
                ref = gyro_only.update(r.time_s, r.imu.angular_velocity, r.imu.linear_acceleration, r.q,
                                       {s: float(w.force[2]) for s, w in r.wrenches.items()})
                k += 1
                if k % 20 == 0:
                    Tt = sim.base_pose()
                    mid = feet_mid()
                    walked += float(np.linalg.norm(mid - last_xy))
                    last_xy = mid
                    trace["truth"].append(_relative(T0_true, Tt))
                    trace["estimate"].append(_relative(T0_est, walker.estimate.base_pose))
                    trace["gyro_only"].append(_relative(T0_ref, ref.base_pose))
                    trace["walked_m"].append(walked)
                    if sim.fallen():
                        fell = True
                        break
            if fell:
                break
        wall = time.perf_counter() - t0
    finally:
        sim.close()
    out = {"seed": seed, "fell": fell, "walked_m": round(walked, 3), "wall_time_s": round(wall, 1)}
    errors = {}
    for name in ("estimate", "gyro_only"):
        pe = np.array([pose_error(e, t) for e, t in zip(trace[name], trace["truth"], strict=True)])
        d = np.maximum(np.array(trace["walked_m"]), 1e-9)
        far = d > 0.5  # ratios over the first half metre say little
        errors[name] = pe
        out[name] = {
            "final_position_error_m": round(float(pe[-1, 0]), 4),
            "final_position_error_pct": round(100 * float(pe[-1, 0]) / walked, 3),
            "worst_position_error_pct_beyond_0.5m": round(100 * float((pe[far, 0] / d[far]).max()), 3),
            "final_heading_error_deg": round(math.degrees(float(pe[-1, 1])), 3),
            "heading_error_deg_per_m": round(abs(math.degrees(float(pe[-1, 1]))) / walked, 3),
            "worst_heading_error_deg_per_m_beyond_0.5m": round(
                float((np.degrees(np.abs(pe[far, 1])) / d[far]).max()), 3),
        }
    out["_trace"] = trace
    out["_errors"] = errors
    return out


def walking(feedback: str, seed: int, steps: int = 20) -> dict:
    sim = build_simulation(SPEC)
    try:
        ctrl = WalkingController(sim.model)
        walker = SimWalker(sim, ctrl, feedback=feedback, sensors=SensorConfig(seed=seed))
        sim.step(200)
        rep = walk_in_sim(walker, scripted_footsteps(ctrl.feet, steps, length_m=0.06)).to_dict()
    finally:
        sim.close()
    return {k: rep[k] for k in ("feedback", "fell", "landing_error_mm", "landing_yaw_error_deg",
                                "final_error_m", "odometry_error_m", "odometry_heading_error_deg")}


def plot(tours: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    t = tours[0]["_trace"]
    for name, style in (("truth", "k-"), ("estimate", "C0--"), ("gyro_only", "C3:")):
        xy = np.array([T[:2, 3] for T in t[name]])
        axes[0].plot(xy[:, 0], xy[:, 1], style, lw=1.5,
                     label={"truth": "ground truth", "estimate": "estimator (leg odometry + IMU)",
                            "gyro_only": "reference: attitude from the gyro alone"}[name])
    axes[0].set_aspect("equal")
    axes[0].set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    axes[0].set_title(f"tour of {tours[0]['walked_m']:.1f} m, sensor seed {tours[0]['seed']}")
    axes[0].legend(fontsize=8, loc="best")
    for tour in tours:
        d = np.array(tour["_trace"]["walked_m"])
        for name, c in (("estimate", "C0"), ("gyro_only", "C3")):
            e = tour["_errors"][name]
            axes[1].plot(d, 1000 * e[:, 0], color=c, lw=1, alpha=0.8,
                         label=f"{name} position [mm]" if tour is tours[0] else None)
            axes[1].plot(d, 10 * np.degrees(np.abs(e[:, 1])), color=c, lw=1, ls=":", alpha=0.8,
                         label=f"{name} |heading| [0.1 deg]" if tour is tours[0] else None)
    d = np.linspace(0, max(t["walked_m"]), 10)
    axes[1].plot(d, 20 * d, "k--", lw=0.8, label="target: 2 % of distance [mm]")
    axes[1].set_xlabel("distance walked [m]")
    axes[1].set_title("error against the ground truth (every seed)")
    axes[1].set_ylim(0, None)
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", help="folder for the plot (default /tmp/ntuhr-bench/state_estimation)")
    ap.add_argument("--plot", help="also write the drift plot here (e.g. docs/images/odometry_drift.png)")
    ap.add_argument("--quick", action="store_true", help="a shorter tour, one seed")
    args = ap.parse_args(argv)
    seeds = args.seeds[:1] if args.quick else args.seeds
    tours = [odometry_tour(s, QUICK_TOUR if args.quick else TOUR) for s in seeds]
    walks = {fb: [walking(fb, s) for s in seeds] for fb in ("estimated", "open_loop", "ground_truth")}
    out = out_dir(args.out, "state_estimation")
    plot(tours, out / "odometry_drift.png")
    if args.plot:
        plot(tours, Path(args.plot))

    def agg(key_path, rows):
        vals = []
        for r in rows:
            v = r
            for k in key_path:
                v = v[k]
            vals.append(v)
        return summary(vals)

    result = {
        "what": "odometry drift against /ground_truth/odom on a tour, and landing error walking on each feedback",
        "sensors": "SensorConfig defaults (the sim node's): gyro 0.002 rad/s noise, 0.003 rad/s bias std; "
                   "accel 0.03 / 0.05 m/s^2; 4096-count encoders; 0.1 N force noise",
        "load_before": os.getloadavg()[0],
        "odometry": {
            "tour": [list(x) for x in (QUICK_TOUR if args.quick else TOUR)],
            "runs": [{k: v for k, v in t.items() if not k.startswith("_")} for t in tours],
            "estimate_final_position_error_pct": agg(("estimate", "final_position_error_pct"), tours),
            "estimate_worst_position_error_pct_beyond_0.5m": agg(("estimate", "worst_position_error_pct_beyond_0.5m"), tours),
            "estimate_heading_error_deg_per_m": agg(("estimate", "heading_error_deg_per_m"), tours),
            "reference_gyro_only_final_position_error_pct": agg(("gyro_only", "final_position_error_pct"), tours),
            "reference_gyro_only_heading_error_deg_per_m": agg(("gyro_only", "heading_error_deg_per_m"), tours),
            "targets": {"position_pct": 2.0, "heading_deg_per_m": 2.0},
            "plot": str(out / "odometry_drift.png"),
        },
        "walking": {
            "scenario": "20 steps of 0.06 m at 0.4 s, straight",
            "runs": walks,
            **{f"{fb}_landing_error_mean_mm": agg(("landing_error_mm", "mean"), rows) for fb, rows in walks.items()},
            "fell": any(r["fell"] for rows in walks.values() for r in rows),
            "target_estimated_mean_mm": 3.0,
        },
    }
    emit(result, name=None if args.quick else "state_estimation")
    return 0


if __name__ == "__main__":
    sys.exit(main())
