"""``ntuhr stereo``: disparity of a pair, Middlebury-style evaluation, calibration.

    ntuhr stereo disparity --left L --right R [--max-disp N] --out FILE
    ntuhr stereo eval DIR... [--baseline sgbm] [--json]
    ntuhr stereo calibrate FOLDER [--pattern 9x6] [--square 0.025] [--out DIR]
    ntuhr stereo offset --left L --right R

Heavy imports (cv2, the matcher) happen inside the commands.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ntuhr_bringup.cli import CliError


def _add_matcher_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("matcher")
    g.add_argument("--method", choices=("asw", "report", "sgbm"), default="asw",
                   help="asw: the adapted real-time colour-weighted matcher (default); report: "
                        "section 3 as the report writes it (32x32 support at 320x240, slow); "
                        "sgbm: OpenCV SGBM")
    g.add_argument("--aggregation", choices=("recursive", "guided", "exact"), default=None,
                   help="support-weight aggregation (default recursive; exact = Yoon-Kweon window, slow)")
    g.add_argument("--lr-mode", choices=("shift", "mirror"), default=None,
                   help="right-view disparity for the left-right check (default shift)")
    g.add_argument("--search", choices=("full", "wus"), default=None,
                   help="candidate search: every disparity (default) or the winner-update search's "
                        "k best by block SAD (the report's multilevel search)")
    g.add_argument("--levels", type=int, default=None,
                   help="winner-update pyramid levels: SAD block 2**levels px (default 2)")
    g.add_argument("--candidates", type=int, default=None,
                   help="disparities the winner-update search passes to the aggregation (default 4)")


def _matcher_config(args: argparse.Namespace, num_disparities: int):
    from ntuhr_common.errors import ConfigError
    from ntuhr_vision.matching import MatcherConfig

    kw: dict = {"num_disparities": int(num_disparities), "method": args.method}
    for name in ("aggregation", "lr_mode", "search", "levels", "candidates"):
        v = getattr(args, name, None)
        if v is not None:
            kw[name] = v
    try:
        return MatcherConfig(**kw)
    except ConfigError as exc:
        raise CliError(str(exc)) from None


def _read_rgb(path: str):
    import cv2

    img = cv2.imread(path, cv2.IMREAD_COLOR)
    if img is None:
        raise CliError(f"cannot read image {path}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def write_disparity(path: Path, disp) -> None:
    """Write a disparity map: .npy (float32, NaN = none), .pfm (float), .png (uint16 = d * 256, 0 = none)."""
    import cv2
    import numpy as np

    suffix = path.suffix.lower()
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".npy":
        np.save(path, disp.astype(np.float32))
    elif suffix == ".pfm":
        h, w = disp.shape
        with path.open("wb") as f:
            f.write(f"Pf\n{w} {h}\n-1.0\n".encode())
            f.write(np.nan_to_num(disp, nan=np.inf)[::-1].astype("<f4").tobytes())
    elif suffix == ".png":
        d16 = np.where(np.isfinite(disp), np.clip(np.rint(disp * 256.0), 1, 65535), 0).astype(np.uint16)
        if not cv2.imwrite(str(path), d16):
            raise CliError(f"cannot write {path}")
    else:
        raise CliError(f"--out {path}: use .npy, .pfm or .png (16-bit, disparity * 256)")


def _rectify_with(folder: Path, left, right):
    """Undistort and rectify a raw pair with ``folder/left.yaml`` and ``folder/right.yaml``."""
    from ntuhr_vision.calibration import load_camera_info
    from ntuhr_vision.rectify import RectificationMaps

    infos = [load_camera_info(folder / f"{side}.yaml") for side in ("left", "right")]
    return RectificationMaps(*infos).rectify(left, right)


def _cmd_disparity(args: argparse.Namespace) -> int:
    import numpy as np

    from ntuhr_vision.errors import VisionError
    from ntuhr_vision.matching import compute_disparity

    out = Path(args.out)
    if out.suffix.lower() not in (".npy", ".pfm", ".png"):
        raise CliError(f"--out {out}: use .npy, .pfm or .png (16-bit, disparity * 256)")
    left, right = _read_rgb(args.left), _read_rgb(args.right)
    if args.max_disp < 2:
        raise CliError(f"--max-disp {args.max_disp} must be >= 2")
    cfg = _matcher_config(args, args.max_disp)
    try:
        if args.calibration:
            left, right = _rectify_with(Path(args.calibration), left, right)
        res = compute_disparity(left, right, cfg)
    except VisionError as exc:
        raise CliError(str(exc)) from None
    write_disparity(out, res.disparity)
    finite = np.isfinite(res.disparity)
    print(f"{out}: {left.shape[1]}x{left.shape[0]}, disparity "
          f"{np.nanmin(res.disparity) if finite.any() else float('nan'):.2f}.."
          f"{np.nanmax(res.disparity) if finite.any() else float('nan'):.2f} px, "
          f"{100 * res.valid_fraction:.1f}% matched before filling, {res.timings_ms['total']:.0f} ms")
    return 0


def evaluate_set(folder: str, cfg_factory, runs: int, baseline: str | None) -> dict:
    """The eval JSON block of one set folder (see ``ntuhr stereo eval``)."""
    from dataclasses import replace

    from ntuhr_vision.evaluation import load_set, resized_pair, score, time_ms
    from ntuhr_vision.matching import compute_disparity

    s = load_set(folder)
    small = resized_pair(s)

    def block(cfg) -> dict:
        res = compute_disparity(s.left, s.right, cfg)
        out = score(res.disparity, s)
        native = time_ms(lambda: compute_disparity(s.left, s.right, cfg), runs)
        cfg64 = replace(cfg, num_disparities=64, min_disparity=0)
        fixed = time_ms(lambda: compute_disparity(small[0], small[1], cfg64), runs)
        out["ms_per_frame"] = round(native["median"], 2)
        out["ms_per_frame_320x240"] = round(fixed["median"], 2)
        # CPU time too: on a shared machine the wall time includes waiting for a core
        out["cpu_ms_per_frame"] = round(native["cpu_median"], 2)
        out["cpu_ms_per_frame_320x240"] = round(fixed["cpu_median"], 2)
        out["valid_before_fill"] = round(100.0 * res.valid_fraction, 2)
        if "search_fraction" in res.stats:
            out["search_fraction"] = round(res.stats["search_fraction"], 4)
        return out

    cfg = cfg_factory(s.ndisp)
    entry: dict = {"name": s.name, "label": s.label, "size": [int(s.left.shape[1]), int(s.left.shape[0])],
                   "ndisp": s.ndisp, "masks": s.masks, "method": {"config": _describe(cfg), **block(cfg)}}
    if baseline == "sgbm":
        # like with like: the same pixels (SGBM's surplus left band covered, see _sgbm) and
        # the same post-processing (holes filled per scanline, then our median)
        sg = replace(cfg, method="sgbm", sgbm_mode="hh")
        entry["sgbm"] = {"config": "OpenCV StereoSGBM HH, stereo_match sample parameters, "
                                   "holes filled per scanline + the same median as ours", **block(sg)}
    return entry


def _describe(cfg) -> str:
    if cfg.method == "sgbm":
        return f"sgbm-{cfg.sgbm_mode}"
    if cfg.method == "report":
        search = f"wus levels={cfg.levels} candidates={cfg.candidates}" if cfg.search == "wus" else "full"
        return f"report window={cfg.window}@320px gamma_c={cfg.gamma_c} search={search}"
    search = f"wus levels={cfg.levels} candidates={cfg.candidates}" if cfg.search == "wus" else "full"
    return f"asw aggregation={cfg.aggregation} search={search} lr={cfg.lr_mode}"


def _cmd_eval(args: argparse.Namespace) -> int:
    from ntuhr_vision.errors import VisionError

    if args.runs < 5:
        raise CliError(f"--runs {args.runs}: timings need at least 5 runs")
    baseline = None if args.baseline == "none" else args.baseline
    sets = []
    for folder in args.dirs:
        if not (Path(folder) / "meta.json").is_file():
            raise CliError(f"{folder} is not a stereo set folder (no meta.json)")
        try:
            sets.append(evaluate_set(folder, lambda n: _matcher_config(args, n), args.runs, baseline))
        except VisionError as exc:
            raise CliError(f"{folder}: {exc}") from None
    if args.json:
        json.dump({"sets": sets}, sys.stdout, indent=2)
        print()
        return 0
    keys = ("bad1_nonocc", "bad1_all", "bad1_disc", "bad2_nonocc", "ms_per_frame", "ms_per_frame_320x240")
    print(f"{'set':<12} {'matcher':<8} {'masks':<9}" + " ".join(f"{k:>20}" for k in keys))
    for e in sets:
        for label in ("method", "sgbm"):
            if label in e:
                print(f"{e['name']:<12} {label:<8} {e['masks']:<9}"
                      + " ".join(f"{e[label].get(k, '-'):>20}" for k in keys))
        if e["label"] != e["name"]:
            print(f"  ({e['label']})")
    return 0


def _parse_pattern(text: str) -> tuple[int, int]:
    try:
        a, b = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CliError(f"--pattern {text!r}: expected COLSxROWS of inner corners, e.g. 9x6") from None
    if a < 2 or b < 2:
        raise CliError(f"--pattern {text}: need at least 2x2 inner corners")
    return a, b


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from ntuhr_vision.calibration import calibrate_folder, rotation_angle_deg, save_camera_info
    from ntuhr_vision.errors import CalibrationError

    if not args.square > 0:
        raise CliError(f"--square {args.square} must be a positive length [m]")
    try:
        cal = calibrate_folder(args.folder, _parse_pattern(args.pattern), args.square, args.min_views)
    except CalibrationError as exc:
        raise CliError(str(exc)) from None
    out = Path(args.out)
    lp = save_camera_info(out / "left.yaml", cal.left)
    rp = save_camera_info(out / "right.yaml", cal.right)
    print(f"{cal.views_used} views; rms left {cal.rms_left:.3f} px, right {cal.rms_right:.3f} px, "
          f"stereo {cal.rms_stereo:.3f} px; baseline {1000 * cal.baseline_m:.1f} mm, "
          f"rotation {rotation_angle_deg(cal.rotation):.2f} deg")
    print(f"wrote {lp} and {rp}")
    return 0


def _cmd_offset(args: argparse.Namespace) -> int:
    from ntuhr_vision.errors import VisionError
    from ntuhr_vision.rectify import OffsetConfig, estimate_vertical_offset

    try:
        off = estimate_vertical_offset(_read_rgb(args.left), _read_rgb(args.right),
                                       OffsetConfig(max_disparity_px=args.max_disp))
    except VisionError as exc:
        raise CliError(str(exc)) from None
    print(f"vertical offset {off.offset_px:+.2f} px (right row = left row + offset), "
          f"spread {off.spread_px:.2f} px over {off.blocks} blocks")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("stereo", help="stereo depth: disparity, evaluation, calibration")
    sub = p.add_subparsers(dest="stereo_command", metavar="STEREO_COMMAND", required=True)

    d = sub.add_parser("disparity", help="disparity map of a rectified pair")
    d.add_argument("--left", required=True, help="left image (reference view)")
    d.add_argument("--right", required=True, help="right image")
    d.add_argument("--max-disp", type=int, default=64, help="number of disparities searched [px]")
    d.add_argument("--out", required=True, help="output: .npy / .pfm (float) or .png (uint16, d*256)")
    d.add_argument("--calibration", default=None, metavar="DIR",
                   help="rectify the raw pair first with DIR/left.yaml and DIR/right.yaml "
                        "(as written by `ntuhr stereo calibrate`)")
    _add_matcher_args(d)
    d.set_defaults(func=_cmd_disparity)

    e = sub.add_parser("eval", help="bad-pixel rates and timing on Middlebury-layout set folders")
    e.add_argument("dirs", nargs="+", metavar="DIR", help="set folders (meta.json, left, right, gt, masks)")
    e.add_argument("--baseline", choices=("sgbm", "none"), default="sgbm",
                   help="reference measured in the same run (default sgbm)")
    e.add_argument("--json", action="store_true", help="print JSON")
    e.add_argument("--runs", type=int, default=5, help="timed runs after one warm-up (>= 5)")
    _add_matcher_args(e)
    e.set_defaults(func=_cmd_eval)

    c = sub.add_parser("calibrate", help="stereo calibration from checkerboard image pairs")
    c.add_argument("folder", help="folder with left/ and right/ subfolders, or left_*/right_* files")
    c.add_argument("--pattern", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    c.add_argument("--square", type=float, default=0.025, help="square side [m] (default 0.025)")
    c.add_argument("--min-views", type=int, default=5, help="pairs with the board needed (default 5)")
    c.add_argument("--out", default=".", help="folder for left.yaml and right.yaml")
    c.set_defaults(func=_cmd_calibrate)

    o = sub.add_parser("offset", help="residual vertical offset of a pair (block matching, median)")
    o.add_argument("--left", required=True)
    o.add_argument("--right", required=True)
    o.add_argument("--max-disp", type=int, default=64, help="horizontal search [px]")
    o.set_defaults(func=_cmd_offset)
