"""Executors: what the spinning thread of a node costs while a worker thread holds the GIL.

    python benchmarks/executors.py [--duration 8] [--rate 100]

Each ntuhr node that computes (simulation, stereo, faces, planner) spins an executor for its
callbacks and does its heavy work in a worker thread of the same process. This reproduces
that shape in one process per executor kind: a node subscribes to ``/clock``-like messages
published at ``--rate`` Hz by a second process, while a worker thread runs pure-Python work
that holds the GIL (as the physics loop and the matcher do). For each executor of
``ntuhr_bringup.runtime.make_executor`` (``multi``, ``single``, ``events``) it reports the CPU
of the spinning thread(s) [% of a core], the callbacks served per second, and the worker's
throughput.

Reference: the same worker alone (no node, no executor) in the same run; ``worker_ratio`` is
the worker's throughput beside that reference (1.0: the executor costs the worker nothing).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from common import emit  # noqa: E402

PUBLISHER = """
import sys, time, rclpy
from rosgraph_msgs.msg import Clock
rclpy.init()
node = rclpy.create_node('bench_clock')
pub = node.create_publisher(Clock, '/bench_clock', 10)
period = 1.0 / float(sys.argv[1])
t = time.perf_counter()
try:
    while rclpy.ok():
        pub.publish(Clock())
        t += period
        time.sleep(max(0.0, t - time.perf_counter()))
except KeyboardInterrupt:
    pass
"""

CHILD = """
import json, sys, threading, time
sys.path.insert(0, sys.argv[3])
from ntuhr_bringup.runtime import make_executor
import psutil, rclpy
from rosgraph_msgs.msg import Clock

kind, duration = sys.argv[1], float(sys.argv[2])
stop = threading.Event()
count = [0]

def work():
    x = 0
    while not stop.is_set():
        for i in range(2000):
            x += i * i
        count[0] += 1

if kind == 'alone':
    t = threading.Thread(target=work); t.start()
    time.sleep(duration); stop.set(); t.join()
    print(json.dumps({'worker_per_s': count[0] / duration})); sys.exit(0)

rclpy.init()
node = rclpy.create_node('bench_exec')
served = [0]
node.create_subscription(Clock, '/bench_clock', lambda m: served.__setitem__(0, served[0] + 1), 10)
ex = make_executor(kind, num_threads=2)
ex.add_node(node)
main_tid = threading.get_native_id()
spin = threading.Thread(target=lambda: ex.spin(), daemon=True)
deadline = time.monotonic() + 15
spin.start()
while node.count_publishers('/bench_clock') == 0 and time.monotonic() < deadline:
    time.sleep(0.05)
time.sleep(1.0)
worker = threading.Thread(target=work); worker.start()
proc = psutil.Process()
skip = {main_tid, worker.native_id}
def cpu():
    return {t.id: t.user_time + t.system_time for t in proc.threads()}
a, s0, c0, t0 = cpu(), served[0], count[0], time.monotonic()
time.sleep(duration)
b, s1, c1, t1 = cpu(), served[0], count[0], time.monotonic()
stop.set(); worker.join()
wall = t1 - t0
executor_cpu = sum(v - a.get(k, v) for k, v in b.items() if k not in skip)
worker_cpu = b[worker.native_id] - a[worker.native_id]
print(json.dumps({'executor_threads_cpu_percent': 100 * executor_cpu / wall,
                  'worker_cpu_percent': 100 * worker_cpu / wall,
                  'callbacks_per_s': (s1 - s0) / wall, 'worker_per_s': (c1 - c0) / wall}), flush=True)
rclpy.try_shutdown()  # ends the spin
spin.join(timeout=5.0)
ex.shutdown(timeout_sec=1.0)
node.destroy_node()
"""


def run_child(kind: str, duration: float, root: str, env: dict) -> dict:
    proc = subprocess.Popen([sys.executable, "-c", CHILD, kind, str(duration), root], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    hung = False
    try:
        stdout, stderr = proc.communicate(timeout=duration + 40)
    except subprocess.TimeoutExpired:  # measured, then stuck in its shutdown: say so
        hung = True
        proc.kill()
        stdout, stderr = proc.communicate()
    lines = [ln for ln in stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"{kind} (exit {proc.returncode}): {stderr.strip()[-400:]}")
    result = json.loads(lines[-1])
    if kind != "alone":
        result["shutdown_hung"] = hung
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=8.0, help="seconds measured per executor")
    ap.add_argument("--rate", type=float, default=100.0, help="messages per second (/clock: 100)")
    ap.add_argument("--kinds", nargs="+", default=["multi", "single", "events"])
    ap.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID (default: from the pid)")
    args = ap.parse_args()
    if not (args.duration > 0 and args.rate > 0):
        print("error: --duration and --rate must be positive", file=sys.stderr)
        return 2

    from ntuhr_bringup.env import child_environment

    root = str(Path(__file__).resolve().parent.parent)
    env = child_environment({"ROS_DOMAIN_ID": str(args.domain if args.domain is not None else 150 + os.getpid() % 50)})
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, str(args.rate)], env=env, start_new_session=True)
    results: dict[str, dict] = {}
    try:
        reference = run_child("alone", args.duration, root, env)
        for kind in args.kinds:
            res = run_child(kind, args.duration, root, env)
            res["worker_ratio"] = res["worker_per_s"] / reference["worker_per_s"]
            # per callback served: independent of how much CPU the loaded machine gave the process
            res["executor_cpu_ms_per_callback"] = (10.0 * res["executor_threads_cpu_percent"] / res["callbacks_per_s"]
                                                   if res["callbacks_per_s"] > 0 else None)
            results[kind] = res
            print(f"{kind}: {json.dumps(res)}", file=sys.stderr)
    finally:
        pub.terminate()
        pub.wait(timeout=10)
    emit({
        "benchmark": "executors",
        "what": f"one node, one subscription at {args.rate:g} Hz, a GIL-holding worker thread; "
                f"{args.duration:g} s per executor",
        "reference": {"worker_alone_per_s": reference["worker_per_s"]},
        "executors": results,
    }, name="executors")
    return 0


if __name__ == "__main__":
    sys.exit(main())
