"""Walking benchmark: the issue's target scenarios in the PyBullet simulation, JSON on stdout.

Scenarios (all 0.4 s per step):

* ``straight``: 20 steps of 0.06 m; ``arc``: 20 steps of 0.06 m turning 0.15 rad per step;
  ``side``: 20 side steps of 0.06 m to the left; ``torso_0.8`` / ``torso_1.2``: straight with
  the torso's mass scaled in the physics only (the controller does not know);
  each closed loop (foot placement on the simulated sole poses, the default) and open loop
  (``feedback=False``: the plan's joint targets only) as the reference.
  Targets: no fall, mean landing error <= 5 mm.
* ``rtf``: 10 straight steps, real-time factor of the physics alone (reference), with the
  stereo pair at 10 Hz rendered in one other process, in two (one per camera: the node's
  default) and in the physics process, as fast as possible; and paced to the wall clock
  with two render processes (the node's default: RTF at most 1). Target: RTF >= 1.0 with the pair at >= 10 Hz. Several
  runs: median and spread.
  ``rtf_wall`` is sim time over wall time (what this machine gave, with whatever else ran);
  ``rtf_cpu`` is sim time over the CPU time of the busier process (physics or renderer);
  ``rtf_idle_estimate_at_10hz`` the factor with a free core per process and the renderer
  doing 10 pairs per simulated second (from the measured CPU cost per pair): what an idle
  2-core machine gives. A due pair is waited for (as in the node), so ``camera_hz`` stays
  at 10 and a renderer slower than the physics shows in ``rtf_wall``.

The walks are deterministic (identical landing errors on repeat: checked and reported); the
RTF depends on the machine's load, which is reported with it.

Usage: ``.venv/bin/python benchmarks/walking.py [--runs 3] [--out /tmp/ntuhr-bench] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

from ntuhr_description.render import StereoWorker
from ntuhr_description.sim_cli import walk_in_sim
from ntuhr_description.walker import SimWalker, WorldSpec, build_simulation
from ntuhr_description.walking import WalkingController, scripted_footsteps

# the simulation node's default physics (30 solver iterations per 1 ms step)
SPEC = WorldSpec(sim_kwargs={"solver_iterations": 30})


def walk(kind: str, *, steps: int = 20, feedback: bool = True, torso: float = 1.0,
         cameras_hz: float | None = None, stereo: StereoWorker | None = None,
         real_time: bool = False) -> dict:
    sim = build_simulation(SPEC)
    try:
        if torso != 1.0:
            sim.scale_link_mass("torso", torso)
        ctrl = WalkingController(sim.model)
        if kind == "arc":
            plan = scripted_footsteps(ctrl.feet, steps, length_m=0.06, turn_rad=0.15)
        elif kind == "side":
            plan = scripted_footsteps(ctrl.feet, steps, length_m=0.0, side_m=0.06)
        else:
            plan = scripted_footsteps(ctrl.feet, steps, length_m=0.06)
        walker = SimWalker(sim, ctrl, feedback=feedback)
        sim.step(200)
        report = walk_in_sim(walker, plan, cameras_hz=cameras_hz, stereo=stereo, real_time=real_time)
        out = report.to_dict()
        out["landing_errors_mm"] = [round(e * 1000, 3) for e in report.landing_errors_m]
        return out
    finally:
        sim.close()


def spread(values: list[float]) -> dict:
    return {"median": round(statistics.median(values), 3), "min": round(min(values), 3),
            "max": round(max(values), 3), "runs": [round(v, 3) for v in values]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=3, help="runs per RTF configuration")
    ap.add_argument("--out", default="/tmp/ntuhr-bench", help="directory for the plot")
    ap.add_argument("--quick", action="store_true", help="6 steps instead of 20, 1 RTF run")
    args = ap.parse_args(argv)
    n = 6 if args.quick else 20
    runs = 1 if args.quick else max(1, args.runs)
    t_start = time.perf_counter()
    result: dict = {"benchmark": "walking", "steps": n, "step_length_m": 0.06, "step_period_s": 0.4,
                    "load_average_at_start": list(os.getloadavg()), "scenarios": {}}
    scen = result["scenarios"]
    cases = [("straight", 1.0), ("arc", 1.0), ("side", 1.0), ("straight", 0.8), ("straight", 1.2)]
    for kind, torso in cases:
        name = kind if torso == 1.0 else f"torso_{torso}"
        closed = walk(kind, steps=n, torso=torso)
        opened = walk(kind, steps=n, torso=torso, feedback=False)
        ratio = (closed["landing_error_mm"]["mean"] / opened["landing_error_mm"]["mean"]
                 if opened["landing_error_mm"]["mean"] else None)
        scen[name] = {
            "closed_loop": closed, "open_loop_reference": opened,
            "mean_error_ratio_closed_vs_open": round(ratio, 4) if ratio is not None else None,
            "target_met": (not closed["fell"]) and closed["landing_error_mm"]["mean"] <= 5.0,
        }
    repeat = walk("straight", steps=n)
    result["deterministic"] = repeat["landing_errors_mm"] == scen["straight"]["closed_loop"]["landing_errors_mm"]

    rtf: dict = {}
    rows: dict[str, dict[str, list[float]]] = {
        k: {"rtf": [], "rtf_cpu": [], "camera_hz": []}
        for k in ("physics_only_reference", "stereo_10hz_render_process", "stereo_10hz_render_2_processes",
                  "stereo_10hz_in_process", "stereo_10hz_render_2_processes_real_time")}
    for _ in range(runs):
        results = {"physics_only_reference": walk("straight", steps=10)}
        for name, procs, real_time in (("stereo_10hz_render_process", 1, False),
                                       ("stereo_10hz_render_2_processes", 2, False),
                                       ("stereo_10hz_render_2_processes_real_time", 2, True)):
            stereo = StereoWorker(SPEC, processes=procs)
            try:
                results[name] = walk("straight", steps=10, cameras_hz=10.0, stereo=stereo,
                                     real_time=real_time)
            finally:
                stereo.close()
        results["stereo_10hz_in_process"] = walk("straight", steps=10, cameras_hz=10.0)
        for k, r in results.items():
            for key in ("rtf", "rtf_cpu", "camera_hz"):
                rows[k][key].append(r[key])
        for name in ("stereo_10hz_render_process", "stereo_10hz_render_2_processes"):
            r = results[name]
            if r["camera_frames"]:
                per_pair = r["render_cpu_time_s"] / r["camera_frames"]
                per_pair_max = r["render_max_cpu_time_s"] / r["camera_frames"]
                rows[name].setdefault("render_cpu_ms_per_pair", []).append(1000 * per_pair)
                # two idle cores, 10 pairs per simulated second: bounded by the busiest
                # process and by half the total CPU
                physics = r["cpu_time_s"] / r["sim_time_s"]
                rows[name].setdefault("rtf_idle_estimate_at_10hz", []).append(
                    1.0 / max(physics, 10.0 * per_pair_max, (physics + 10.0 * per_pair) / 2.0))
    ref = rows["physics_only_reference"]
    for k, row in rows.items():
        rtf[k] = {"rtf_wall": spread(row["rtf"]), "rtf_cpu": spread(row["rtf_cpu"]),
                  "camera_hz": spread(row["camera_hz"]),
                  **{extra: spread(row[extra]) for extra in ("render_cpu_ms_per_pair", "rtf_idle_estimate_at_10hz")
                     if row.get(extra)},
                  "rtf_wall_ratio_vs_reference": round(statistics.median(row["rtf"]) / statistics.median(ref["rtf"]), 3),
                  "rtf_cpu_ratio_vs_reference": round(statistics.median(row["rtf_cpu"]) / statistics.median(ref["rtf_cpu"]), 3)}
    w = rows["stereo_10hz_render_2_processes"]
    rt = rows["stereo_10hz_render_2_processes_real_time"]
    rtf["target_met_wall"] = statistics.median(rt["rtf"]) >= 0.99 and statistics.median(rt["camera_hz"]) >= 9.9
    est = w.get("rtf_idle_estimate_at_10hz") or [0.0]
    rtf["target_met_idle_estimate"] = statistics.median(est) >= 1.0
    rtf["load_average_at_end"] = list(os.getloadavg())
    result["rtf"] = rtf
    result["wall_time_s"] = round(time.perf_counter() - t_start, 1)

    out = Path(args.out)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        out.mkdir(parents=True, exist_ok=True)
        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=False)
        for name, s in scen.items():
            axes[0].plot(s["closed_loop"]["landing_errors_mm"], "o-", ms=3, label=name)
            axes[1].plot(s["open_loop_reference"]["landing_errors_mm"], "o-", ms=3, label=name)
        for ax, title in zip(axes, ("closed loop (default)", "open loop (reference)"), strict=True):
            ax.axhline(5.0, color="k", ls="--", lw=0.8)
            ax.set_title(f"landing error per step, {title}")
            ax.set_xlabel("step")
            ax.set_ylabel("sole vs plan [mm]")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.tight_layout()
        png = out / "walking_landing_error.png"
        fig.savefig(png, dpi=110)
        result["plot"] = str(png)
    except Exception as exc:  # noqa: BLE001 - the numbers matter more than the picture
        result["plot_error"] = str(exc)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
