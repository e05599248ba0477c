"""Stereo matching on the Middlebury sets against OpenCV SGBM, measured in the same run.

    .venv/bin/python benchmarks/stereo.py [--sets tsukuba venus motorcycle] [--runs 5]
        [--exact tsukuba,venus] [--out /tmp/ntuhr-bench]

For every set of ``$NTUHR_DATA/stereo`` (or ``--sets``), each matcher variant is scored
(bad-1 / bad-2 non-occluded and all, no-estimate pixels counted bad) at the native size
with the set's disparity range, and timed (median, min, max of ``--runs`` runs after a
warm-up) at the native size and on the pair resized to 320x240 with 64 disparities (the
robot's head cameras). Variants:

* ``asw`` -- the default: recursive colour-weighted aggregation, LR check by volume shift;
* ``asw_mirror`` -- the same with the right view matched on its own (mirrored pair);
* ``asw_guided`` -- guided-filter aggregation (colour-guided box windows);
* ``asw_pyramid`` -- the multilevel search: full search on a half-size pyramid level, then
  each pixel keeps only 2 d +- 2 around its winner and a close runner-up (winner-update
  pruning) at full size; ``asw_pyramid_mirror`` the same with the mirrored LR check;
* ``asw_exact`` -- Yoon-Kweon's window sum (33x33, gamma_c = 10, the report's values),
  the reference the approximations are judged against; slow, so only on ``--exact`` sets
  and timed once;
* ``sgbm`` -- OpenCV StereoSGBM HH with the stereo_match sample parameters, its holes filled
  per scanline from the background (the baseline, as in ../shared/notes/ompl-opencv.md);
* ``sgbm_median`` -- the same plus our 5x5 median post-processing (same post-processing as
  ``asw``, for a like-for-like view).

Prints JSON (with ratios against ``sgbm``) and writes ``stereo.png`` (disparity maps) under
``--out``. The machine's load average is recorded: timings on a shared machine are upper
bounds.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from ntuhr_bringup.datapath import data_dir
from ntuhr_vision.evaluation import load_set, resized_pair, score, time_ms
from ntuhr_vision.matching import MatcherConfig, compute_disparity

VARIANTS = {
    "asw": {},
    "asw_mirror": {"lr_mode": "mirror"},
    "asw_guided": {"aggregation": "guided"},
    "asw_pyramid": {"levels": 1},
    "asw_pyramid_mirror": {"levels": 1, "lr_mode": "mirror"},
    "asw_exact": {"aggregation": "exact"},
    "sgbm": {"method": "sgbm", "sgbm_mode": "hh", "median_size": 0},
    "sgbm_median": {"method": "sgbm", "sgbm_mode": "hh"},
}


def run_set(folder: Path, runs: int, with_exact: bool, variants: set[str]) -> tuple[dict, dict]:
    s = load_set(folder)
    small = resized_pair(s)
    out: dict = {"name": s.name, "size": [int(s.left.shape[1]), int(s.left.shape[0])], "ndisp": s.ndisp,
                 "variants": {}}
    maps = {}
    for name, kw in VARIANTS.items():
        if (name == "asw_exact" and not with_exact) or name not in variants | {"asw", "sgbm"}:
            continue
        cfg = replace(MatcherConfig(num_disparities=s.ndisp), **kw)
        t0 = time.perf_counter()
        res = compute_disparity(s.left, s.right, cfg)
        first_ms = (time.perf_counter() - t0) * 1e3
        entry = score(res.disparity, s)
        entry["valid_before_fill"] = round(100 * res.valid_fraction, 2)
        if name == "asw_exact":
            entry["ms_per_frame"] = {"median": round(first_ms, 1), "runs": 1}
        else:
            t = time_ms(lambda cfg=cfg: compute_disparity(s.left, s.right, cfg), runs)
            entry["ms_per_frame"] = {k: round(v, 2) for k, v in t.items()}
            cfg64 = replace(cfg, num_disparities=64)
            t = time_ms(lambda cfg64=cfg64: compute_disparity(small[0], small[1], cfg64), runs)
            entry["ms_per_frame_320x240"] = {k: round(v, 2) for k, v in t.items()}
        out["variants"][name] = entry
        maps[name] = res.disparity
        print(f"{s.name:<11} {name:<12} bad1_nonocc {entry['bad1_nonocc']:6.2f}%  "
              f"{entry['ms_per_frame']['median']:9.1f} ms", file=sys.stderr)
    ref = out["variants"]["sgbm"]
    out["ratios_vs_sgbm"] = {
        name: {
            "bad1_nonocc": round(v["bad1_nonocc"] / max(ref["bad1_nonocc"], 1e-9), 3),
            **({"time_320x240": round(v["ms_per_frame_320x240"]["median"]
                                      / ref["ms_per_frame_320x240"]["median"], 2)}
               if "ms_per_frame_320x240" in v else {}),
        }
        for name, v in out["variants"].items() if name not in ("sgbm",)
    }
    return out, {"set": s, "maps": maps}


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cols = ["left", "truth", "asw", "sgbm"]
    fig, axes = plt.subplots(len(results), len(cols), figsize=(3.2 * len(cols), 2.6 * len(results)),
                             squeeze=False)
    for row, r in enumerate(results):
        s = r["set"]
        vmax = float(np.nanmax(s.gt))
        for c, name in enumerate(cols):
            ax = axes[row, c]
            if name == "left":
                ax.imshow(s.left)
            elif name == "truth":
                ax.imshow(s.gt, cmap="turbo", vmin=0, vmax=vmax)
            else:
                ax.imshow(r["maps"][name], cmap="turbo", vmin=0, vmax=vmax)
            ax.set_title(f"{s.name}: {name}", fontsize=9)
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", nargs="*", default=None, help="set names under $NTUHR_DATA/stereo")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help="comma list of variants to run (asw and sgbm are always run)")
    ap.add_argument("--exact", default="tsukuba,venus",
                    help="comma list of sets to run the (slow) exact Yoon-Kweon reference on; '' = none")
    ap.add_argument("--out", default="/tmp/ntuhr-bench")
    args = ap.parse_args()
    root = data_dir() / "stereo"
    if not root.is_dir():
        print(f"no stereo data at {root} (set NTUHR_DATA)", file=sys.stderr)
        return 2
    names = args.sets or sorted(p.name for p in root.iterdir() if (p / "meta.json").is_file())
    exact = {n for n in args.exact.split(",") if n}
    results, extras = [], []
    for name in names:
        r, extra = run_set(root / name, max(5, args.runs), name in exact, set(args.variants.split(",")))
        results.append(r)
        extras.append(extra)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plot(extras, out / "stereo.png")
    summary = {
        "targets": {"bad1_nonocc_below_sgbm_on_every_set": all(
            r["variants"]["asw"]["bad1_nonocc"] < r["variants"]["sgbm"]["bad1_nonocc"] for r in results),
            "ms_per_frame_320x240_max": max(r["variants"]["asw"]["ms_per_frame_320x240"]["median"]
                                            for r in results)},
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "cpu_count": os.cpu_count(),
        "sets": results,
        "plot": str(out / "stereo.png"),
    }
    json.dump(summary, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
