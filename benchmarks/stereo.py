"""Stereo matching on the Middlebury sets beside OpenCV SGBM, measured in the same run.

    .venv/bin/python benchmarks/stereo.py [--sets tsukuba venus motorcycle] [--runs 9]
        [--exact tsukuba] [--report-sets tsukuba,venus] [--before REV] [--out /tmp/ntuhr-bench/stereo]

Two parts, both in one process:

* **Time per frame at 320x240 with 64 disparities** (the robot's head cameras): each set's
  pair resized, our default matcher, OpenCV StereoSGBM 3-way and HH (the same OpenCV
  sample parameters) run round-robin ``--runs`` times after a warm-up; median wall and
  process-CPU time, and the ratios ours / SGBM. SGBM is timed as OpenCV's ``compute``
  alone (with OpenCV's default thread count, and 3-way also on one thread as ours runs),
  and inside our pipeline with the same hole filling and median as ours (like with like:
  both produce a dense map).
* **Accuracy** at the native size and range (bad-1 / bad-2 %, no-estimate pixels counted
  bad, Middlebury's official masks where the set has them, else derived ones -- see the
  ``masks`` field; Motorcycle is the 1/4-size copy), for each variant:

  * ``asw`` -- the default: compiled recursive colour-weighted aggregation, LR by shift;
  * ``asw_mirror`` -- the right view matched on its own (mirrored pair);
  * ``asw_guided`` -- guided-filter aggregation;
  * ``asw_wus`` / ``asw_wus_mirror`` -- the winner-update search hands its 4 best
    disparities by 4x4 block SAD to the aggregation (``search_fraction`` = full-resolution
    candidate costs it evaluated / pixels x disparities);
  * ``asw_exact`` -- Yoon-Kweon's window sum (33x33, gamma_c = 10), only on ``--exact`` sets;
  * ``asw_integer`` -- the default without the sub-pixel fit (integer winners);
  * ``asw_wm`` -- the default plus the weighted median of the filled pixels (the report
    mode's post-processing; off in the default for its time);
  * ``report`` -- section 3 as the report writes it (``method="report"``,
    :mod:`ntuhr_vision.report_asw`: 32x32 support at 320 px scaled to the set, gamma 10,
    colour cost, ordering / one-to-one uniqueness / photometric and chromatic limits), every
    disparity a candidate, filled pixels set by the colour-weighted median;
    ``report_no_wm`` -- the same matches post-processed without the weighted median;
    ``report_wus`` -- the winner-update search's 4 best by 4x4 block SAD as the
    candidates (Fig. 8);
  * ``sgbm_hh`` / ``sgbm_3way`` -- OpenCV, holes filled per scanline; ``*_median`` the same
    plus our 5x5 median (the default's post-processing), ``*_wm`` plus the weighted median
    of the filled pixels too (the report mode's), all on the pixels ours covers;

  Each entry also splits bad-1 non-occluded (``where``, points of the non-occluded pixels):
  bad among the checked matches / among the filled pixels / near discontinuities (official
  masks), and ``rounded``: bad-1 of the map rounded to whole pixels (the estimates that are
  a whole pixel off count as good then: what sub-pixel output costs at this threshold).
  * ``before`` (with ``--before REV``) -- the default matcher of commit REV (its
    ``ntuhr_vision/matching.py`` loaded from git), scored in the same run.

Also measures numba's first-use compile time (a fresh cache in a child process) and the
time to load the cached kernels (a second child). Prints JSON and writes
``benchmarks/results/stereo.json`` (via ``benchmarks/common.py: emit``).
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit, out_dir  # noqa: E402

from ntuhr_bringup.datapath import data_dir  # noqa: E402
from ntuhr_vision.evaluation import load_set, resized_pair, score  # noqa: E402
from ntuhr_vision.matching import VALID, MatcherConfig, compute_disparity, postprocess  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

VARIANTS = {
    "asw": {},
    "asw_mirror": {"lr_mode": "mirror"},
    "asw_guided": {"aggregation": "guided"},
    "asw_wus": {"search": "wus"},
    "asw_wus_mirror": {"search": "wus", "lr_mode": "mirror"},
    "asw_exact": {"aggregation": "exact"},
    "asw_integer": {"subpixel": False},
    "asw_wm": {"wm_radius": 9},
    "report": {"method": "report"},
    "report_wus": {"method": "report", "search": "wus"},
    "sgbm_hh": {"method": "sgbm", "sgbm_mode": "hh", "median_size": 0},
    "sgbm_hh_median": {"method": "sgbm", "sgbm_mode": "hh"},
    "sgbm_3way": {"method": "sgbm", "sgbm_mode": "3way", "median_size": 0},
    "sgbm_3way_median": {"method": "sgbm", "sgbm_mode": "3way"},
    "sgbm_hh_wm": {"method": "sgbm", "sgbm_mode": "hh", "wm_radius": 9},
    "sgbm_3way_wm": {"method": "sgbm", "sgbm_mode": "3way", "wm_radius": 9},
}
#: post-processing variants scored on another variant's checked matches (no second match)
DERIVED = {"report_no_wm": ("report", {"report_wm_radius": 0})}
#: the SGBM variants with the post-processing ours has (the report mode's: + weighted median)
SGBM_POST = ("sgbm_hh_median", "sgbm_3way_median", "sgbm_hh_wm", "sgbm_3way_wm")


def _opencv_sgbm(mode: int):
    """OpenCV StereoSGBM at 64 disparities with the stereo_match sample parameters."""
    bs = 3
    return cv2.StereoSGBM_create(minDisparity=0, numDisparities=64, blockSize=bs, P1=8 * 3 * bs * bs,
                                 P2=32 * 3 * bs * bs, disp12MaxDiff=1, preFilterCap=63, uniquenessRatio=10,
                                 speckleWindowSize=100, speckleRange=32, mode=mode)


def _one_thread(fn):
    """Run fn with OpenCV limited to one thread (ours runs on one; OpenCV's default uses all)."""
    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return fn()
    finally:
        cv2.setNumThreads(n)


def time_320(s, runs: int, with_report: bool = False) -> dict:
    """Round-robin timing of ours and SGBM on the pair resized to 320x240, 64 disparities."""
    left, right = resized_pair(s)
    bgr = [cv2.cvtColor(im, cv2.COLOR_RGB2BGR) for im in (left, right)]
    ours = MatcherConfig(num_disparities=64)
    sg3, sghh = _opencv_sgbm(cv2.STEREO_SGBM_MODE_SGBM_3WAY), _opencv_sgbm(cv2.STEREO_SGBM_MODE_HH)
    cfg3, cfghh = replace(ours, method="sgbm", sgbm_mode="3way"), replace(ours, method="sgbm", sgbm_mode="hh")
    jobs = {
        "asw": lambda: compute_disparity(left, right, ours),
        "sgbm_3way_opencv": lambda: sg3.compute(*bgr),
        "sgbm_hh_opencv": lambda: sghh.compute(*bgr),
        "sgbm_3way_opencv_1thread": lambda: _one_thread(lambda: sg3.compute(*bgr)),
        "sgbm_3way_pipeline": lambda: compute_disparity(left, right, cfg3),
        "sgbm_hh_pipeline": lambda: compute_disparity(left, right, cfghh),
    }
    wall: dict[str, list[float]] = {k: [] for k in jobs}
    cpu: dict[str, list[float]] = {k: [] for k in jobs}
    for fn in jobs.values():
        fn()  # warm-up
    for _ in range(runs):
        for name, fn in jobs.items():
            c, t = time.process_time(), time.perf_counter()
            fn()
            wall[name].append((time.perf_counter() - t) * 1e3)
            cpu[name].append((time.process_time() - c) * 1e3)
    out = {name: {"wall_ms_median": round(statistics.median(wall[name]), 2),
                  "wall_ms_min": round(min(wall[name]), 2),
                  "cpu_ms_median": round(statistics.median(cpu[name]), 2)} for name in jobs}
    ratios = {}
    for ref in ("sgbm_3way_opencv", "sgbm_hh_opencv", "sgbm_3way_pipeline", "sgbm_hh_pipeline",
                "sgbm_3way_opencv_1thread"):
        ratios[f"asw_vs_{ref}"] = {
            k: round(out["asw"][k] / out[ref][k], 2) for k in ("wall_ms_median", "cpu_ms_median")}
    result = {"runs": runs, "opencv_threads": cv2.getNumThreads(), "ms": out, "ratios": ratios}
    if with_report:
        # seconds per frame: one run, beside the default's median of this run
        c, t = time.process_time(), time.perf_counter()
        compute_disparity(left, right, replace(ours, method="report"))
        result["report_one_run"] = {"wall_ms": round((time.perf_counter() - t) * 1e3, 1),
                                    "cpu_ms": round((time.process_time() - c) * 1e3, 1),
                                    "cpu_vs_asw": round((time.process_time() - c) * 1e3
                                                        / out["asw"]["cpu_ms_median"], 1)}
    return result


def load_before(rev: str):
    """The matching module of commit ``rev`` (read from git), imported under another name."""
    text = subprocess.run(["git", "show", f"{rev}:ntuhr_vision/matching.py"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp(prefix="ntuhr-before-")) / "matching_before.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("matching_before", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def accuracy(s, variants: list[str], with_exact: bool, before, maps: dict | None = None,
             with_report: bool = True) -> dict:
    """Scores of each variant on set s (their disparity maps into ``maps`` by name)."""
    out = {}
    for name in variants:
        if name in DERIVED:
            continue  # scored beside its base variant
        if (name == "asw_exact" and not with_exact) or (name.startswith("report") and not with_report):
            continue
        cfg = replace(MatcherConfig(num_disparities=s.ndisp), **VARIANTS[name])
        c, t = time.process_time(), time.perf_counter()
        res = compute_disparity(s.left, s.right, cfg)
        entry = {**score(res.disparity, s), "valid_before_fill": round(100 * res.valid_fraction, 2),
                 "ms_native": round((time.perf_counter() - t) * 1e3, 1),
                 "cpu_ms_native": round((time.process_time() - c) * 1e3, 1)}
        if "search_fraction" in res.stats:
            entry["search_fraction"] = round(res.stats["search_fraction"], 4)
        entry["where"] = where_bad(res.disparity, res.labels == VALID, s)
        out[name] = entry
        if maps is not None:
            maps[name] = res.disparity
        print(f"{s.name:<11} {name:<17} bad1_nonocc {entry['bad1_nonocc']:6.2f}%", file=sys.stderr)
        for derived, (base, change) in DERIVED.items():
            if base == name and derived in variants:
                # the same checked matches (``raw``), another post-processing
                disp = postprocess(res.raw, s.left, replace(cfg, **change))
                out[derived] = {**score(disp, s), "valid_before_fill": entry["valid_before_fill"],
                                "where": where_bad(disp, res.labels == VALID, s)}
                print(f"{s.name:<11} {derived:<17} bad1_nonocc {out[derived]['bad1_nonocc']:6.2f}%",
                      file=sys.stderr)
    if before is not None:
        res = before.compute_disparity(s.left, s.right, before.MatcherConfig(num_disparities=s.ndisp))
        out["before"] = score(res.disparity, s)
    return out


def where_bad(disp, valid, s) -> dict:
    """bad-1 non-occluded split by where the pixels are, in points of the non-occluded pixels."""
    m = s.mask_nonocc
    n = max(int(m.sum()), 1)
    bad = m & ~(np.abs(disp - s.gt) <= 1.0)  # NaN counts bad
    out = {"checked": round(100 * int((bad & valid).sum()) / n, 3),
           "filled": round(100 * int((bad & ~valid).sum()) / n, 3)}
    if s.mask_disc is not None:
        out["near_discontinuities"] = round(100 * int((bad & s.mask_disc).sum()) / n, 3)
    out["rounded"] = round(100 * int((m & ~(np.abs(np.rint(disp) - s.gt) <= 1.0)).sum()) / n, 3)
    return out


#: Yoon & Kweon's adaptive support weights in Middlebury's v2 table, bad-1 non-occluded [%]
PUBLISHED_ASW = {"tsukuba": 1.38, "venus": 0.71}


def published_gaps(results: list) -> dict:
    """Points above the published ASW figures (official masks only) and the issue's targets:
    the default within 1 point, the report mode within 0.3 points (either side)."""
    out: dict = {}
    for variant, limit in (("asw", 1.0), ("report", 0.3)):
        gaps = {r["name"]: round(r["accuracy"][variant]["bad1_nonocc"] - PUBLISHED_ASW[r["name"]], 3)
                for r in results if r["name"] in PUBLISHED_ASW and r["masks"] == "official"
                and variant in r["accuracy"]}
        if gaps:
            out[f"{variant}_minus_published_asw"] = gaps
            out[f"{variant}_within_{limit}_of_published"] = all(abs(g) <= limit for g in gaps.values())
            out[f"{variant}_at_most_{limit}_above_published"] = all(g <= limit for g in gaps.values())
    for variant in ("asw", "report"):
        scored = [r for r in results if any(k in r["accuracy"] for k in SGBM_POST)]
        if scored and all(variant in r["accuracy"] for r in scored):  # a set left out decides nothing
            out[f"{variant}_below_sgbm_on_every_set"] = all(
                r["accuracy"][variant]["bad1_nonocc"] < min(r["accuracy"][k]["bad1_nonocc"]
                                                            for k in SGBM_POST if k in r["accuracy"])
                for r in scored)
    return out


def compile_times() -> dict:
    """numba: seconds to compile the default matcher's kernels into a fresh cache (and all
    groups: + the winner-update search, the exact window sum and the report mode), then to
    load them from it."""
    code = ("from ntuhr_vision import compiled; m = compiled.ensure_compiled(); "
            "print(m, m + compiled.ensure_compiled('wus') + compiled.ensure_compiled('exact')"
            " + compiled.ensure_compiled('report'))")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(ROOT)}
        runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                               check=True, timeout=600) for _ in range(2)]
    (m0, a0), (m1, a1) = (tuple(float(v) for v in r.stdout.split()) for r in runs)
    return {"first_use_compile_s": round(m0, 2), "cached_load_s": round(m1, 2),
            "all_groups_first_use_compile_s": round(a0, 2), "all_groups_cached_load_s": round(a1, 2),
            "first_use_message": runs[0].stderr.strip().splitlines()[0] if runs[0].stderr else ""}


def plot(sets: list, maps: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = ["left", "truth"] + [v for v in ("asw", "report", "sgbm_hh_median") if all(v in maps[s.name] for s in sets)]
    fig, axes = plt.subplots(len(sets), len(cols), figsize=(3.2 * len(cols), 2.6 * len(sets)), squeeze=False)
    for row, s in enumerate(sets):
        vmax = float(np.nanmax(s.gt))
        for c, name in enumerate(cols):
            ax = axes[row, c]
            img = s.left if name == "left" else s.gt if name == "truth" else maps[s.name][name]
            ax.imshow(img, **({} if name == "left" else {"cmap": "turbo", "vmin": 0, "vmax": vmax}))
            ax.set_title(f"{s.name}: {name}", fontsize=9)
            ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", nargs="*", default=None, help="set names under $NTUHR_DATA/stereo")
    ap.add_argument("--runs", type=int, default=9, help="timed round-robin runs at 320x240 (>= 5)")
    ap.add_argument("--variants", default=",".join([*VARIANTS, *DERIVED]), help="comma list of accuracy variants")
    ap.add_argument("--exact", default="", help="comma list of sets to run the slow exact reference on")
    ap.add_argument("--report-sets", default=None,
                    help="comma list of sets to run the report-mode variants on (default: every set; "
                         "seconds to minutes per set)")
    ap.add_argument("--before", default=None, metavar="REV",
                    help="also score the default matcher of git commit REV in this run")
    ap.add_argument("--no-compile-time", action="store_true", help="skip the numba compile measurement")
    ap.add_argument("--out", default=None, help="folder for stereo.png")
    args = ap.parse_args()
    root = data_dir() / "stereo"
    if not root.is_dir():
        print(f"no stereo data at {root} (set NTUHR_DATA)", file=sys.stderr)
        return 2
    if args.runs < 5:
        print(f"--runs {args.runs}: need at least 5", file=sys.stderr)
        return 2
    names = args.sets or sorted(p.name for p in root.iterdir() if (p / "meta.json").is_file())
    variants = [v for v in args.variants.split(",") if v]
    unknown = set(variants) - set(VARIANTS) - set(DERIVED)
    if unknown:
        print(f"unknown variants {sorted(unknown)}; known: {', '.join([*VARIANTS, *DERIVED])}", file=sys.stderr)
        return 2
    compile_info = None if args.no_compile_time else compile_times()
    before = load_before(args.before) if args.before else None
    exact = {n for n in args.exact.split(",") if n}
    report_sets = set(names) if args.report_sets is None else {n for n in args.report_sets.split(",") if n}
    results, sets, maps = [], [], {}
    load_start = list(os.getloadavg())
    for name in names:
        s = load_set(root / name)
        sets.append(s)
        with_report = name in report_sets
        timing = time_320(s, args.runs, with_report and "report" in variants)
        maps[s.name] = {}
        acc = accuracy(s, variants, name in exact, before, maps[s.name], with_report)
        results.append({"name": s.name, "label": s.label, "masks": s.masks, "size": list(s.left.shape[1::-1]),
                        "ndisp": s.ndisp, "time_320x240x64": timing, "accuracy": acc})
    png = out_dir(args.out, "stereo") / "stereo.png"
    plot(sets, maps, png)
    def worst(ref: str, key: str) -> float:
        return max(r["time_320x240x64"]["ratios"][f"asw_vs_{ref}"][key] for r in results)

    # the target: at most 3x the time of OpenCV SGBM-3WAY (its ``compute`` alone) in
    # the same run, on every set. Judged on process-CPU time (the work, what the robot's two
    # shared cores pay); the wall-time ratios are reported beside it: ours runs on one
    # thread, OpenCV on both cores when the second one is free
    raw_wall, raw_cpu = worst("sgbm_3way_opencv", "wall_ms_median"), worst("sgbm_3way_opencv", "cpu_ms_median")
    summary = {
        "what": "ms per frame at 320x240x64 (our default matcher vs OpenCV SGBM timed round-robin in this "
                "process) and bad-pixel rates at native size (official Middlebury masks where present)",
        "targets": {
            "asw_vs_sgbm_3way_opencv_max_ratio_wall": raw_wall,
            "asw_vs_sgbm_3way_opencv_max_ratio_cpu": raw_cpu,
            "asw_vs_sgbm_3way_opencv_1thread_max_ratio_wall": worst("sgbm_3way_opencv_1thread", "wall_ms_median"),
            "at_most_3x_sgbm_3way": raw_cpu <= 3.0,
            "at_most_3x_sgbm_3way_wall": raw_wall <= 3.0,
            "asw_vs_sgbm_3way_pipeline_max_ratio_wall": worst("sgbm_3way_pipeline", "wall_ms_median"),
            "asw_vs_sgbm_3way_pipeline_max_ratio_cpu": worst("sgbm_3way_pipeline", "cpu_ms_median"),
            "bad1_nonocc_below_sgbm_hh_median_on_every_set": all(
                r["accuracy"]["asw"]["bad1_nonocc"] < r["accuracy"]["sgbm_hh_median"]["bad1_nonocc"]
                for r in results if "sgbm_hh_median" in r["accuracy"]),
            **published_gaps(results),
        },
        "numba": compile_info,
        "load_average_start": [round(v, 2) for v in load_start],
        "load_average_end": [round(v, 2) for v in os.getloadavg()],
        "cpu_count": os.cpu_count(),
        "before_rev": args.before,
        "sets": results,
        "plot": str(png),
    }
    emit(summary, name="stereo")
    return 0


if __name__ == "__main__":
    sys.exit(main())
