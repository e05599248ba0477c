"""The head pair's render cost: TinyRenderer alone against the composite renderer, same run.

    python benchmarks/render.py [--reps 5] [--walks 2]

1. CPU ms per 320x240 image (``time.process_time`` of this process, which runs both
   renderers) on the default world with its face billboards (the shared data's photos; the
   bare default world when they are absent): the walk's start view turned and moved (8
   views) and 24 random views over the map, the two renderers alternated ``--reps`` times.
   The same run counts the pixels where the two pictures differ, the largest depth
   difference, and runs the stereo matcher (``compute_disparity``, default config) on the
   start pair from each renderer.
2. ``ntuhr sim walk --steps 20 --length 0.06 --period 0.4 --cameras 10 --json`` with
   ``--renderer tiny`` and ``--renderer composite`` alternately ``--walks`` times each:
   rtf, rtf_cpu, and the CPU seconds per simulated second of the physics process and of
   the two render processes.

Writes benchmarks/results/render.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit, summary  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
WORLD = ROOT / "ntuhr_description" / "worlds" / "default.yaml"
WALK = ["sim", "walk", "--steps", "20", "--length", "0.06", "--period", "0.4", "--cameras", "10", "--json"]


def _spec():
    from ntuhr_description.walker import WorldSpec
    from ntuhr_description.world import load_billboard_images, read_world_faces

    placed, _ = load_billboard_images(read_world_faces(WORLD))
    spec = WorldSpec(map_path=str(WORLD),
                     billboards=tuple((rgb, f.x, f.y, f.z, f.yaw, f.width_m) for rgb, f in placed))
    return spec, len(placed)


def _views(T0: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    from ntuhr_description.robot_model import rpy_to_matrix

    out = []
    for k in range(8):  # the start view turned and moved
        yaw, d = k * 0.8, 0.4 * (k % 3)
        T = np.eye(4)
        T[:3, :3] = rpy_to_matrix(0.0, 0.0, yaw) @ T0[:3, :3]
        T[:3, 3] = T0[:3, 3] + [d * math.cos(yaw), d * math.sin(yaw), 0.0]
        out.append(T)
    for _ in range(24):  # anywhere on the map, any heading, looking down or past the horizon
        T = np.eye(4)
        T[:3, :3] = rpy_to_matrix(rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.9), rng.uniform(-math.pi, math.pi))
        T[:3, 3] = T0[:3, 3] + [rng.uniform(-2.5, 2.5), rng.uniform(-2.5, 2.5), 0.0]
        T[2, 3] = rng.uniform(0.1, 1.5)
        out.append(T)
    return out


def per_image(reps: int) -> dict:
    from ntuhr_description.floor_render import CompositeRenderer, ensure_compiled
    from ntuhr_description.walker import build_simulation
    from ntuhr_vision.matching import compute_disparity

    compile_s = ensure_compiled()
    spec, faces = _spec()
    sim = build_simulation(spec)
    try:
        views = _views(sim.camera_poses()[0], np.random.default_rng(5))
        pair = sim.camera_poses()
        comp = CompositeRenderer(sim)
        comp.close()  # shown again: each renderer hides / shows the floor around its own batch

        def tiny_batch():
            return [sim._render(T, depth=True) for T in views]  # noqa: SLF001

        def comp_batch():
            comp._sync_floor()  # noqa: SLF001 - hide the floor again
            out = [comp.render(T, depth=True) for T in views]
            comp.close()
            return out

        ms = {"tiny": [], "composite": []}
        for _ in range(reps):
            for name, fn in (("tiny", tiny_batch), ("composite", comp_batch)):
                t0 = time.process_time()
                fn()
                ms[name].append((time.process_time() - t0) / len(views) * 1e3)
        a, b = tiny_batch(), comp_batch()
        differ = [int(((x != y).any(axis=2) | (dx != dy)).sum()) for (x, dx), (y, dy) in zip(a, b, strict=True)]
        depth_diff = max(float(np.abs(dx - dy).max()) for (_, dx), (_, dy) in zip(a, b, strict=True))
        tl, tr = (sim._render(T) for T in pair)  # noqa: SLF001
        comp._sync_floor()  # noqa: SLF001
        cl, cr = (comp.render(T) for T in pair)
        comp.close()
        d_tiny = compute_disparity(tl, tr).disparity
        d_comp = compute_disparity(cl, cr).disparity
        same = (d_tiny == d_comp) | (np.isnan(d_tiny) & np.isnan(d_comp))
    finally:
        sim.close()
    pixels = len(views) * a[0][0].shape[0] * a[0][0].shape[1]
    return {
        "world": f"default.yaml with {faces} face billboards",
        "views": len(views),
        "image": f"{a[0][0].shape[1]}x{a[0][0].shape[0]}",
        "numba_compile_or_load_s": round(compile_s, 2),
        "cpu_ms_per_image": {k: summary(v) for k, v in ms.items()},
        "ratio_tiny_over_composite": summary(t / c for t, c in zip(ms["tiny"], ms["composite"], strict=True)),
        "pixels_differing": sum(differ),
        "pixels_compared": pixels,
        "views_with_a_difference": sum(d > 0 for d in differ),
        "max_depth_difference_m": depth_diff,
        "start_pair_disparity_pixels_differing": int((~same).sum()),
    }


def walk(renderer: str) -> dict:
    env = dict(os.environ)
    out = subprocess.run([sys.executable, "-m", "ntuhr_bringup.cli", *WALK, "--renderer", renderer],
                         capture_output=True, text=True, timeout=900, env=env)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"ntuhr sim walk failed ({out.returncode}): {out.stderr.strip()[-300:]}")
    rep = json.loads(lines[-1])
    sim_s = rep["sim_time_s"]
    return {
        "renderer": renderer,
        "rtf": rep["rtf"], "rtf_cpu": rep["rtf_cpu"], "camera_hz": rep["camera_hz"], "fell": rep["fell"],
        "sim_time_s": sim_s,
        "physics_cpu_s_per_sim_s": round(rep["cpu_time_s"] / sim_s, 3),
        "render_cpu_s_per_sim_s": round(rep["render_cpu_time_s"] / sim_s, 3),
        "total_cpu_s_per_sim_s": round((rep["cpu_time_s"] + rep["render_cpu_time_s"]) / sim_s, 3),
        "loadavg_1min": os.getloadavg()[0],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=5, help="alternations of the two renderers per image batch")
    ap.add_argument("--walks", type=int, default=2, help="sim walks per renderer, alternated")
    args = ap.parse_args()
    if args.reps < 1 or args.walks < 0:
        print("error: --reps must be >= 1 and --walks >= 0", file=sys.stderr)
        return 2
    images = per_image(args.reps)
    walks = {"tiny": [], "composite": []}
    for _ in range(args.walks):
        for name in ("tiny", "composite"):
            walks[name].append(walk(name))
    result = {
        "benchmark": "render",
        "reference": "TinyRenderer for the whole picture (renderer tiny), timed in the same run, alternated",
        "per_image": images,
        "walk_command": "ntuhr " + " ".join(WALK) + " --renderer tiny|composite",
        "walks": walks,
    }
    if args.walks:
        for key in ("rtf", "rtf_cpu", "render_cpu_s_per_sim_s", "total_cpu_s_per_sim_s"):
            result[f"walk_{key}"] = {k: summary(r[key] for r in v) for k, v in walks.items()}
    emit(result, name="render")
    return 0


if __name__ == "__main__":
    sys.exit(main())
