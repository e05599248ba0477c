"""ms per 320x240 image message, both ways, against a naive per-element conversion.

    python benchmarks/conversions.py [--runs N]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit, summary, time_runs  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=50)
    args = ap.parse_args()

    from sensor_msgs.msg import Image

    from ntuhr_bringup.conversions import array_to_image, image_to_array

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    depth = rng.uniform(0.2, 3.0, (240, 320)).astype(np.float32)
    rgb_msg = array_to_image(rgb, "rgb8")
    depth_msg = array_to_image(depth, "32FC1")

    def naive_to_msg():  # the per-element way: a Python list into msg.data
        m = Image(height=240, width=320, encoding="rgb8", step=960)
        m.data = rgb.ravel().tolist()
        return m

    def naive_from_msg():
        return np.array(list(rgb_msg.data), dtype=np.uint8).reshape(240, 320, 3)

    res = {
        "benchmark": "conversions",
        "image": "320x240",
        "ours_ms": {
            "rgb8_to_msg": summary(1e3 * t for t in time_runs(lambda: array_to_image(rgb, "rgb8"), args.runs)),
            "rgb8_from_msg": summary(1e3 * t for t in time_runs(lambda: image_to_array(rgb_msg), args.runs)),
            "32FC1_to_msg": summary(1e3 * t for t in time_runs(lambda: array_to_image(depth, "32FC1"), args.runs)),
            "32FC1_from_msg": summary(1e3 * t for t in time_runs(lambda: image_to_array(depth_msg), args.runs)),
        },
        "reference": "naive per-element list conversion",
        "reference_ms": {
            "rgb8_to_msg": summary(1e3 * t for t in time_runs(naive_to_msg, max(5, args.runs // 5))),
            "rgb8_from_msg": summary(1e3 * t for t in time_runs(naive_from_msg, max(5, args.runs // 5))),
        },
    }
    res["ratio"] = {
        k: res["reference_ms"][k]["median"] / res["ours_ms"][k]["median"] for k in ("rgb8_to_msg", "rgb8_from_msg")
    }
    emit(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
