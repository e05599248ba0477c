"""Makes the README's pictures: one recorded run of the default bringup, drawn by ``ntuhr plot``.

    .venv/bin/python docs/images/make_pictures.py [--goal X Y YAW] [--out docs/images] [--keep BAG]
                                                  [--depth-at S]

What it does is what a user does: ``ntuhr bringup --record BAG`` (the default world and
every node), ``ntuhr goal X Y YAW`` once the planner has a map, a wait until the planner
says the goal is reached (or ``--timeout``), Ctrl-C, then ``ntuhr plot BAG -o OUT --depth-at S``. The
default goal lies behind the box 1.8 m ahead of the robot, past the two people: the robot
has to see the box with its stereo cameras and walk round it. Exits non-zero with the
reason if the run did not reach the goal (the pictures are still drawn).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
NTUHR = [sys.executable, "-m", "ntuhr_bringup.cli"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--goal", type=float, nargs=3, default=[2.5, 0.0, 0.0], metavar=("X", "Y", "YAW"))
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "images")
    ap.add_argument("--timeout", type=float, default=300.0, help="longest wait for arrival [s]")
    ap.add_argument("--keep", type=Path, help="keep the bag here (default: a temporary folder)")
    ap.add_argument("--depth-at", type=float, default=20.0, metavar="S",
                    help="the depth picture's frame: S seconds into the bag (the robot on its way, the box and "
                         "the people in view; default 20)")
    args = ap.parse_args()

    sys.path.insert(0, str(REPO))
    from ntuhr_bringup.env import child_environment

    env = child_environment()
    tmp = Path(tempfile.mkdtemp(prefix="ntuhr-pictures-"))
    bag = args.keep or tmp / "run"
    if bag.exists():
        print(f"make_pictures: {bag} exists; give another --keep", file=sys.stderr)
        return 2
    proc = subprocess.Popen(NTUHR + ["bringup", "--record", str(bag), "--duration", str(args.timeout + 120)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, cwd=REPO)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(line.rstrip()) for line in proc.stdout], daemon=True).start()

    def wait(pattern: str, timeout_s: float) -> bool:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and proc.poll() is None:
            if any(rx.search(line) for line in list(lines)):
                return True
            time.sleep(0.2)
        return False

    reached = False
    reason = ""
    try:
        if not wait(r"(\d+)/\1 nodes up", 180):
            reason = "the bringup did not come up"
        elif not wait(r"\[planner\].*map \d+x\d+ at", 60):
            reason = "the planner got no map"
        else:
            res = subprocess.run(NTUHR + ["goal", *map(str, args.goal), "--wait-for", "ntuhr_planner",
                                          "ntuhr_bag_recorder"], env=env, capture_output=True, text=True, timeout=90)
            if res.returncode != 0:
                reason = res.stderr.strip()
            else:
                reached = wait(r"\[planner\].*goal \(.*\) reached", args.timeout)
                reason = "" if reached else f"the goal was not reached within {args.timeout:g} s"
                time.sleep(3.0)  # the last /map and /faces after arrival
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)  # as a user stops it
        proc.wait(timeout=60)
    res = subprocess.run(NTUHR + ["plot", str(bag), "-o", str(args.out), "--depth-at", str(args.depth_at)],
                         env=env, capture_output=True, text=True)
    print(res.stdout, end="")
    if res.returncode != 0:
        print(f"make_pictures: ntuhr plot failed: {res.stderr.strip()}", file=sys.stderr)
        return 1
    if args.keep is None:
        shutil.rmtree(tmp, ignore_errors=True)
    if not reached:
        tail = "\n".join(line for line in lines if "[planner]" in line)[-2000:]
        print(f"make_pictures: {reason}\n{tail}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
