"""The issue's simulation target, as a user runs it, beside its physics-only reference.

    python benchmarks/sim_walk.py [--runs 1]

Runs ``ntuhr sim walk --steps 20 --length 0.06 --period 0.4 --cameras 10 --json`` (unpaced,
the head pair at 10 Hz rendered by two other processes) and the same walk without cameras,
alternately, ``--runs`` times each. Reported per run: ``rtf`` (sim over wall time),
``rtf_physics`` (sim time over the wall time of the control ticks alone, same run: the
reference the cameras' cost shows against), ``rtf_cpu`` (sim time over the busiest
process's CPU time: what two free cores would give) and the load average around it.
Target: rtf >= 1.5 with the cameras. Writes benchmarks/results/sim_walk.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit, summary  # noqa: E402

WALK = ["sim", "walk", "--steps", "20", "--length", "0.06", "--period", "0.4", "--json"]
KEYS = ("rtf", "rtf_physics", "rtf_cpu", "camera_hz", "cpu_time_s", "render_cpu_time_s", "wall_time_s", "fell")


def walk(extra: list[str]) -> dict:
    out = subprocess.run([sys.executable, "-m", "ntuhr_bringup.cli", *WALK, *extra], capture_output=True,
                         text=True, timeout=600)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"ntuhr sim walk failed ({out.returncode}): {out.stderr.strip()[-300:]}")
    rep = json.loads(lines[-1])
    return {k: rep[k] for k in KEYS} | {"loadavg_1min": os.getloadavg()[0]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=1)
    args = ap.parse_args()
    if args.runs < 1:
        print("error: --runs must be >= 1", file=sys.stderr)
        return 2
    cams, physics = [], []
    for _ in range(args.runs):
        cams.append(walk(["--cameras", "10"]))
        physics.append(walk([]))
    emit({
        "benchmark": "sim_walk",
        "command": "ntuhr " + " ".join(WALK) + " --cameras 10",
        "reference": "rtf_physics of the same run; the same walk without cameras, alternated",
        "with_cameras": cams,
        "without_cameras": physics,
        "rtf_with_cameras": summary(r["rtf"] for r in cams),
        "rtf_physics_same_run": summary(r["rtf_physics"] for r in cams),
        "rtf_without_cameras": summary(r["rtf"] for r in physics),
        "rtf_cpu_with_cameras": summary(r["rtf_cpu"] for r in cams),
        "ratio_rtf_over_physics_same_run": summary(r["rtf"] / r["rtf_physics"] for r in cams),
        "target_met": min(r["rtf"] for r in cams) >= 1.5,
    }, name="sim_walk")
    return 0


if __name__ == "__main__":
    sys.exit(main())
