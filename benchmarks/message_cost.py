"""CPU per message: what the bringup pays for each of its high-rate messages.

    python benchmarks/message_cost.py [--messages 3000] [--seconds 8] [--rounds 2]

Two parts, each against its reference in the same run:

* **publishing** (``publish``): CPU time (``time.process_time``) per message of building and
  publishing each of the simulation's senses and the state node's ``/odom`` as a message
  object (``ntuhr_bringup.conversions``, rclpy converting it into C) and as bytes laid out
  once (``raw_senses``, ``raw_odom``), one matched subscriber in another process of the same
  machine (Fast DDS delivers to it);
* **/clock in a node that uses sim time** (``clock``): a child process spins one node with
  ``use_sim_time`` (rclpy's TimeSource subscribes ``/clock``; the node has the parameter
  services every node has) in ``run_node``'s executor; this process publishes ``/clock`` at
  100 Hz, then at 20 Hz (the default ``clock_rate_hz`` before and after), alternating for
  ``--rounds``, each for ``--seconds`` of wall time; the child's CPU seconds (psutil) per
  second, per message.

Writes ``benchmarks/results/message_cost.json``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit, summary  # noqa: E402

CLOCK_NODE = """
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Empty
from ntuhr_bringup.runtime import run_node

class ClockUser(Node):
    def __init__(self, **kw):
        super().__init__("clock_user", parameter_overrides=[Parameter("use_sim_time", value=True)], **kw)
        self.create_publisher(Empty, "/clock_user_ready", 1)

run_node(ClockUser)
"""

SINK_NODE = """
import rclpy, sys
from rclpy.node import Node
from ntuhr_bringup.bag_ros import import_message_type
from ntuhr_bringup.runtime import QOS_STREAM, run_node

TOPICS = {t: import_message_type(ty) for t, ty in (a.split("=") for a in sys.argv[1:])}

class Sink(Node):
    def __init__(self, **kw):
        super().__init__("message_cost_sink", **kw)
        for topic, cls in TOPICS.items():
            self.create_subscription(cls, topic, lambda m: None, QOS_STREAM, raw=True)

run_node(Sink)
"""


def _wait(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise SystemExit(f"timed out waiting for {what}")
        time.sleep(0.05)


def _stop(proc: subprocess.Popen) -> None:
    """Ctrl-C to a helper process, killed if it has not ended within 10 s."""
    proc.send_signal(2)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()


def publish_costs(node, n: int) -> dict:
    """us of CPU per message, message object vs bytes, for each topic (one subscriber each)."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu, JointState

    from ntuhr_bringup.conversions import (
        imu_to_msg,
        joint_state_to_msg,
        ns_to_stamp,
        odometry_to_msg,
        update_odometry,
        wrench_to_msg,
    )
    from ntuhr_bringup.runtime import QOS_STREAM
    from ntuhr_description import raw_senses
    from ntuhr_description.raw_odom import OdometryBytes

    rng = np.random.default_rng(0)
    names = [f"joint_{i:02d}" for i in range(24)]
    q, dq, e = (rng.normal(size=24) for _ in range(3))
    w, a = rng.normal(size=3), rng.normal(size=3)
    variances = {0: 1e-4, 7: 1e-4, 14: 1e-4, 21: 1e-5, 28: 1e-5, 35: 1e-4}
    odom_msg = odometry_to_msg((0.0,) * 3, (0.0, 0.0, 0.0, 1.0), (0.0,) * 6, frame_id="odom",
                               child_frame_id="base_link", pose_variances=variances)
    imu_b = raw_senses.ImuBytes("torso", angular_velocity_variance=1e-5, linear_acceleration_variance=3e-3)
    wrench_b = raw_senses.WrenchBytes("l_sole")
    joints_b = raw_senses.JointStateBytes(names)
    odom_b = OdometryBytes("odom", "base_link", pose_variances=variances)
    cases = {
        "/imu": (Imu,
                 lambda ns: imu_to_msg(w, a, frame_id="torso", stamp=ns_to_stamp(ns), angular_velocity_variance=1e-5,
                                       linear_acceleration_variance=3e-3),
                 lambda ns: imu_b.pack(ns, w, a)),
        "/l_sole/wrench": (WrenchStamped,
                           lambda ns: wrench_to_msg(w, a, frame_id="l_sole", stamp=ns_to_stamp(ns)),
                           lambda ns: wrench_b.pack(ns, w, a)),
        "/joint_states": (JointState,
                          lambda ns: joint_state_to_msg(names, q, dq, e, stamp=ns_to_stamp(ns)),
                          lambda ns: joints_b.pack(ns, q, dq, e)),
        "/odom": (Odometry,
                  lambda ns: update_odometry(odom_msg, w, (0.0, 0.0, 0.0, 1.0), np.r_[w, a], stamp=ns_to_stamp(ns)),
                  lambda ns: odom_b.pack(ns, w.tolist(), (0.0, 0.0, 0.0, 1.0), np.r_[w, a].tolist())),
    }
    prefix = "/message_cost"
    pubs = {t: node.create_publisher(c[0], prefix + t, QOS_STREAM) for t, c in cases.items()}
    sink = subprocess.Popen([sys.executable, "-c", SINK_NODE,
                             *(f"{prefix}{t}={c[0].__module__.split('.')[0]}/msg/{c[0].__name__}"
                               for t, c in cases.items())], start_new_session=True)
    try:
        _wait(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), 60, "the sink's subscriptions")
        out = {}
        for topic, (_, as_object, as_bytes) in cases.items():
            pub = pubs[topic]
            per = {"object": [], "bytes": []}
            for _ in range(3):  # alternate, so that both see the same load
                for kind, build in (("object", as_object), ("bytes", as_bytes)):
                    t0 = time.process_time()
                    for k in range(n):
                        pub.publish(build(k * 5_000_000))
                        if k % 100 == 99:
                            time.sleep(0.001)  # let the sink keep up (its queue is 100 deep)
                    per[kind].append((time.process_time() - t0) / n * 1e6)
            med = {k: float(np.median(v)) for k, v in per.items()}
            out[topic] = {"object_us": med["object"], "bytes_us": med["bytes"],
                          "ratio_bytes_to_object": med["bytes"] / med["object"],
                          "runs_us": per}
        return out
    finally:
        _stop(sink)


def clock_costs(node, seconds: float, rounds: int) -> dict:
    """CPU seconds per wall second of a node that uses sim time, /clock at 100 and 20 Hz."""
    import psutil
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Empty

    from ntuhr_bringup.conversions import ns_to_stamp
    from ntuhr_bringup.runtime import QOS_DEFAULT

    pub = node.create_publisher(Clock, "/clock", QOS_DEFAULT)
    ready = node.create_subscription(Empty, "/clock_user_ready", lambda m: None, 1)
    child = subprocess.Popen([sys.executable, "-c", CLOCK_NODE], start_new_session=True)
    proc = psutil.Process(child.pid)
    try:
        _wait(lambda: pub.get_subscription_count() >= 1 and ready.get_publisher_count() >= 1, 60,
              "the clock user's /clock subscription")
        sim_ns = 0
        runs: dict[str, list[float]] = {"100": [], "20": []}
        for _ in range(rounds):
            for rate in (100, 20):
                period = 1.0 / rate
                c0 = sum(proc.cpu_times()[:2])
                t0 = time.monotonic()
                k = 0
                while True:
                    due = t0 + k * period
                    now = time.monotonic()
                    if due - t0 >= seconds:
                        break
                    if due > now:
                        time.sleep(due - now)
                    sim_ns += int(period * 1e9)
                    pub.publish(Clock(clock=ns_to_stamp(sim_ns)))
                    k += 1
                wall = time.monotonic() - t0
                runs[str(rate)].append((sum(proc.cpu_times()[:2]) - c0) / wall)
        cpu = {r: float(np.median(v)) for r, v in runs.items()}
        per_msg_ms = (cpu["100"] - cpu["20"]) / 80 * 1e3  # the 80 messages a second the lower rate saves
        return {"cpu_s_per_s_at_100_hz": cpu["100"], "cpu_s_per_s_at_20_hz": cpu["20"],
                "ratio_20_to_100": cpu["20"] / cpu["100"] if cpu["100"] > 0 else None,
                "cpu_ms_per_clock_message": per_msg_ms, "runs": runs, "seconds_per_run": seconds}
    finally:
        _stop(child)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--messages", type=int, default=3000, help="messages per publishing run")
    ap.add_argument("--seconds", type=float, default=8.0, help="wall seconds per /clock run")
    ap.add_argument("--rounds", type=int, default=2, help="/clock runs per rate, alternating")
    args = ap.parse_args()
    if args.messages < 100 or args.seconds <= 0 or args.rounds < 1:
        print("message_cost: --messages >= 100, --seconds > 0 and --rounds >= 1", file=sys.stderr)
        return 2

    import os

    import rclpy

    from ntuhr_bringup.env import configure_environment

    configure_environment()
    domain = 90 + os.getpid() % 10
    os.environ["ROS_DOMAIN_ID"] = str(domain)  # the children's too: away from a running bringup
    rclpy.init(domain_id=domain)
    node = rclpy.create_node("message_cost")
    try:
        publish = publish_costs(node, args.messages)
        clock = clock_costs(node, args.seconds, args.rounds)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    emit({
        "benchmark": "message_cost",
        "publish": publish,
        "clock": clock,
        "summary_bytes_to_object": summary(v["ratio_bytes_to_object"] for v in publish.values()),
        "reference": "publish: the same message as an object (conversions) in the same run; clock: the same node "
                     "at 100 Hz of /clock, alternated with 20 Hz",
        "loadavg": list(os.getloadavg()),
    }, name="message_cost")
    return 0


if __name__ == "__main__":
    sys.exit(main())
