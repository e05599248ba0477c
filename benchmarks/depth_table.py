"""Table 4 of the NTUHR report: disparity versus depth, and depth resolution, on NTUHR-II's
head cameras (320x240, f = 277.13 px, B = 0.06 m).

    .venv/bin/python benchmarks/depth_table.py [--seeds 5] [--out /tmp/ntuhr-bench]

A synthetic rig: for each distance 0.30 .. 1.50 m a fronto-parallel textured plane is
rendered into an exact rectified pair (sub-pixel disparity ``f B / Z``, ``--seeds``
random textures, Gaussian camera noise of ``--noise`` grey levels added to both images),
matched with the default matcher, and triangulated. Per distance the
table gives the true disparity, the measured disparity and depth (median over the plane's
matched pixels, then over seeds), the depth error, the **nominal resolution** (depth spanned
by one pixel of disparity, ``Z^2 / (f B)``, what an integer matcher can tell apart) and the
**measured resolution** (the spread of the sub-pixel depth estimates: 1.4826 x MAD over the
plane, median over seeds). Compared with the same pipeline using integer disparities
(``subpixel=False``), measured in the same run. JSON on stdout, ``depth_table.png`` under
``--out``.

``--rig sim`` (also part of ``--rig both``, the default) repeats the table on the PyBullet
simulation of NTUHR-II (``ntuhr_description.sim``): the robot stands, a textured wall is
placed at each distance in front of the left camera, the head pair is rendered by
PyBullet and matched, and the depth of the wall's pixels is compared with the renderer's
own depth buffer (an independent ground truth: the rendering is not the synthetic warp).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from ntuhr_vision.depth import StereoCamera, disparity_to_depth
from ntuhr_vision.matching import MatcherConfig, compute_disparity
from ntuhr_vision.synthetic import plane_pair

DISTANCES_M = [0.30, 0.35, 0.40, 0.45, 0.50, 0.60, 0.70, 0.80, 0.90, 1.00, 1.10, 1.20, 1.30, 1.40, 1.50]


def _noisy(img: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    if sigma <= 0:
        return img
    return np.clip(img + rng.normal(0.0, sigma, img.shape), 0, 255).astype(np.uint8)


def measure(cam: StereoCamera, z: float, cfg: MatcherConfig, seeds: int, noise: float) -> dict:
    d_true = cam.disparity_of(z)
    rows = []
    for seed in range(seeds):
        rng = np.random.default_rng(1000 + seed)
        pair = plane_pair(d_true, size=(cam.width, cam.height), rng=rng)
        res = compute_disparity(_noisy(pair.left, noise, rng), _noisy(pair.right, noise, rng), cfg)
        inner = np.zeros(res.raw.shape, bool)
        inner[8:-8, int(np.ceil(d_true)) + 8 : -8] = True  # pixels whose match is in view
        disp = res.raw[inner]
        disp = disp[np.isfinite(disp)]
        depth = disparity_to_depth(disp[None, :], cam)[0]
        depth = depth[np.isfinite(depth)]
        med = float(np.median(depth))
        rows.append({
            "disparity": float(np.median(disp)),
            "depth": med,
            "spread": float(1.4826 * np.median(np.abs(depth - med))),
            "matched": float(disp.size / inner.sum()),
        })
    depth = float(np.median([r["depth"] for r in rows]))
    return {
        "depth_m": z,
        "disparity_true_px": round(d_true, 3),
        "disparity_px": round(float(np.median([r["disparity"] for r in rows])), 3),
        "measured_depth_m": round(depth, 4),
        "error_mm": round(1000 * (depth - z), 2),
        "error_percent": round(100 * (depth - z) / z, 3),
        "nominal_resolution_mm": round(1000 * cam.depth_resolution(z), 2),
        "measured_resolution_mm": round(1000 * float(np.median([r["spread"] for r in rows])), 2),
        "matched_percent": round(100 * float(np.median([r["matched"] for r in rows])), 2),
    }


def sim_table(distances: list[float], cfg: MatcherConfig) -> list[dict]:
    """The wall-at-distance table on the PyBullet head cameras (see the module docstring)."""
    from ntuhr_description.sim import Simulation
    from ntuhr_description.world import Box

    rows = []
    with Simulation() as sim:
        sim.reset_pose(0.0, 0.0, 0.0)
        info = sim.camera_info()
        cam = StereoCamera(fx=info.fx, fy=info.fy, cx=info.cx, cy=info.cy, baseline_m=info.baseline_m,
                           width=info.width, height=info.height)
        cam_x = float(sim.camera_poses()[0][0, 3])
        floor_depth = sim.render_depth("left")
        for z in distances:
            wall = sim.add_box(Box((cam_x + z + 0.025, 0.0, 0.5), (0.05, 3.0, 1.0)))
            left, right = sim.render_stereo()
            truth = sim.render_depth("left")
            sim.pb.removeBody(wall, physicsClientId=sim.client)
            on_wall = np.abs(truth - floor_depth) > 0.01
            on_wall[:, : int(cam.disparity_of(float(np.median(truth[on_wall])))) + 4] = False
            res = compute_disparity(left, right, cfg)
            depth = disparity_to_depth(res.raw, cam)
            ok = on_wall & np.isfinite(depth)
            err = depth[ok] - truth[ok]
            zt = float(np.median(truth[on_wall]))
            rows.append({
                "wall_distance_m": z,
                "median_true_depth_m": round(zt, 4),
                "median_depth_m": round(float(np.median(depth[ok])), 4),
                "median_abs_error_mm": round(1000 * float(np.median(np.abs(err))), 2),
                "bias_mm": round(1000 * float(np.median(err)), 2),
                "p95_abs_error_mm": round(1000 * float(np.percentile(np.abs(err), 95)), 2),
                "nominal_resolution_mm": round(1000 * cam.depth_resolution(zt), 2),
                "matched_percent": round(100 * float(ok.sum() / max(on_wall.sum(), 1)), 2),
                "wall_pixels": int(on_wall.sum()),
            })
    return rows


def plot(table: list[dict], integer: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    z = [r["depth_m"] for r in table]
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    a.plot([r["disparity_true_px"] for r in table], z, "k-", label="f B / d")
    a.plot([r["disparity_px"] for r in table], [r["measured_depth_m"] for r in table], "o", label="measured")
    a.set_xlabel("disparity [px]")
    a.set_ylabel("depth [m]")
    a.legend()
    a.grid(alpha=0.3)
    b.semilogy(z, [r["nominal_resolution_mm"] for r in table], "k-", label="1 px of disparity (Z^2 / f B)")
    b.semilogy(z, [max(r["measured_resolution_mm"], 0.01) for r in table], "o-", label="sub-pixel spread")
    b.semilogy(z, [max(abs(r["error_mm"]), 0.01) for r in table], "s--", label="|error| sub-pixel")
    b.semilogy(z, [max(abs(r["error_mm"]), 0.01) for r in integer], "x:", label="|error| integer")
    b.set_xlabel("depth [m]")
    b.set_ylabel("[mm]")
    b.legend(fontsize=8)
    b.grid(alpha=0.3, which="both")
    fig.suptitle("NTUHR-II head stereo (320x240, f = 277.13 px, B = 60 mm)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--noise", type=float, default=2.0, help="camera noise, grey-level std (0 = none)")
    ap.add_argument("--out", default="/tmp/ntuhr-bench")
    ap.add_argument("--rig", choices=("synthetic", "sim", "both"), default="both")
    args = ap.parse_args()
    cam = StereoCamera()
    cfg = MatcherConfig(num_disparities=64)
    sim_rows = None
    if args.rig in ("sim", "both"):
        try:
            sim_rows = sim_table([0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.2, 1.5], cfg)
        except ImportError as exc:
            print(f"simulated rig unavailable: {exc}", file=sys.stderr)
    if args.rig == "sim":
        json.dump({"sim_table": sim_rows, "load_average": [round(v, 2) for v in os.getloadavg()]},
                  sys.stdout, indent=2)
        print()
        return 0
    table = [measure(cam, z, cfg, args.seeds, args.noise) for z in DISTANCES_M]
    integer = [measure(cam, z, replace(cfg, subpixel=False), args.seeds, args.noise) for z in DISTANCES_M]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plot(table, integer, out / "depth_table.png")

    def band(rows: list[dict], lo: float, hi: float, key: str) -> float:
        return round(float(np.median([r[key] for r in rows if lo <= r["depth_m"] <= hi])), 2)

    json.dump({
        "camera": {"fx_px": cam.fx, "baseline_m": cam.baseline_m, "size": [cam.width, cam.height]},
        "seeds": args.seeds,
        "noise_grey_levels": args.noise,
        "summary": {
            "nominal_resolution_mm_0.3_0.6": band(table, 0.3, 0.6, "nominal_resolution_mm"),
            "nominal_resolution_mm_0.6_1.5": band(table, 0.6, 1.5, "nominal_resolution_mm"),
            "measured_resolution_mm_0.3_0.6": band(table, 0.3, 0.6, "measured_resolution_mm"),
            "measured_resolution_mm_0.6_1.5": band(table, 0.6, 1.5, "measured_resolution_mm"),
            "max_abs_error_percent_subpixel": round(max(abs(r["error_percent"]) for r in table), 3),
            "max_abs_error_percent_integer": round(max(abs(r["error_percent"]) for r in integer), 3),
            "error_ratio_subpixel_vs_integer": round(
                float(np.mean([abs(r["error_mm"]) for r in table]))
                / max(float(np.mean([abs(r["error_mm"]) for r in integer])), 1e-9), 3),
        },
        "table": table,
        "integer_disparity_table": integer,
        "sim_table": sim_rows,
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "plot": str(out / "depth_table.png"),
    }, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
