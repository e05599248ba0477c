"""The chaos part of ``soak.py --chaos``: a random node SIGKILLed every period, a witness of
what was published, and the check that the soak's bag kept everything flushed.

* :class:`Chaos` picks a node at random (seeded) every ``period_s`` and SIGKILLs it; bringup
  must restart it.
* :class:`Witness` subscribes (reliable, in its own rclpy context) to a few reliable topics
  and keeps a hash of every message it receives, with its arrival time; it also notes the
  planner's "goal ... reached" statuses on /diagnostics.
* At the end the recorder itself is SIGKILLed (a crash, not a stop), the bag is rebuilt with
  ``ntuhr bag recover``, and :func:`check_bag` looks up every witnessed message that arrived
  more than ``margin_s`` before that kill (the recorder flushes about every second) in it.
  A message the witness got and the bag lacks is a loss; messages that arrive within
  ``grace_s`` of a restart of their publisher are reported apart (the recorder and the
  witness discover a restarted publisher each on its own, one can match first).
"""

from __future__ import annotations

import hashlib
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

#: topics compared between the witness and the bag: reliable ones (a best-effort sample may
#: reach one subscriber and not the other), with who publishes them
WITNESSED = {
    "/odom": "sim", "/joint_states": "sim", "/map": "mapping", "/plan": "planner", "/footsteps": "planner",
}
GOAL_REACHED = re.compile(r"goal \(([-\d.]+), ([-\d.]+)\) reached")


def _digest(data: bytes) -> bytes:
    return hashlib.blake2b(data, digest_size=16).digest()


class Chaos:
    """SIGKILL a random node (not the recorder or other helpers) every ``period_s`` from ``first_at_s``."""

    def __init__(self, seed: int, period_s: float, first_at_s: float) -> None:
        self.rng = np.random.default_rng(seed)
        self.period_s = float(period_s)
        self.next_at = float(first_at_s)
        self.kills: list[dict] = []

    def maybe_kill(self, now_s: float, t_mono: float, processes: dict) -> None:
        """``processes``: module name -> psutil.Process of the running nodes."""
        if now_s < self.next_at:
            return
        nodes = sorted(m for m in processes if not m.startswith("ntuhr_bringup."))
        if nodes:
            module = nodes[int(self.rng.integers(len(nodes)))]
            pid = processes[module].pid
            try:
                os.kill(pid, signal.SIGKILL)
                self.kills.append({"t_s": round(now_s, 1), "t_mono": t_mono, "module": module, "pid": pid})
            except ProcessLookupError:
                pass
        self.next_at += self.period_s


class Witness:
    """What the stack published, as one more reliable subscriber saw it."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from ntuhr_bringup.bag_ros import import_message_type
        from ntuhr_bringup.bags import CONTRACT_TOPICS

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("ntuhr_chaos_witness", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.seen: dict[str, list[tuple[float, bytes]]] = {t: [] for t in WITNESSED}
        self.reached: list[tuple[float, str]] = []
        self.odom: list[tuple[float, float, float]] = []  # (arrival, x, y)
        for topic in WITNESSED:
            msgtype, tq = CONTRACT_TOPICS[topic]
            qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if tq.transient_local else DurabilityPolicy.VOLATILE)
            self.node.create_subscription(import_message_type(msgtype), topic,
                                          lambda d, t=topic: self._on_message(t, d), qos, raw=True)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 50)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._spin, daemon=True)
        self._t.start()

    def _on_message(self, topic: str, data: bytes) -> None:
        now = time.monotonic()
        self.seen[topic].append((now, _digest(data)))
        if topic == "/odom":
            from nav_msgs.msg import Odometry
            from rclpy.serialization import deserialize_message

            p = deserialize_message(data, Odometry).pose.pose.position
            self.odom.append((now, p.x, p.y))

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.ex.spin_once(timeout_sec=0.1)

    def _diag(self, msg) -> None:
        for s in msg.status:
            if GOAL_REACHED.search(s.message) and (not self.reached or self.reached[-1][1] != s.message):
                self.reached.append((time.monotonic(), s.message))

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._t.join(timeout=2)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def kill_recorder(root_pid: int) -> float | None:
    """SIGKILL the bringup's recorder (``ntuhr bag record``); the monotonic time, or None."""
    import psutil

    for p in psutil.Process(root_pid).children(recursive=True):
        try:
            cmd = p.cmdline()
        except psutil.Error:
            continue
        if "bag" in cmd and "record" in cmd:
            t = time.monotonic()
            p.kill()
            return t
    return None


def recover(bag: Path, env: dict) -> dict:
    res = subprocess.run([sys.executable, "-m", "ntuhr_bringup.cli", "bag", "recover", str(bag), "--json"],
                         env=env, capture_output=True, text=True, timeout=600)
    if res.returncode != 0:
        return {"ok": False, "error": res.stderr.strip()}
    import json

    return {"ok": True, **json.loads(res.stdout)}


def check_bag(bag: Path, witness: Witness, cutoff_mono: float, restarts: dict[str, list[float]],
              grace_s: float = 3.0) -> dict:
    """Per witnessed topic: messages the witness got before ``cutoff_mono``, how many of them the
    bag holds, the losses (outside ``grace_s`` after a restart of the topic's publisher)."""
    from ntuhr_bringup.bags import read_messages

    in_bag: dict[str, set[bytes]] = {t: set() for t in WITNESSED}
    for m in read_messages(bag, WITNESSED):
        in_bag[m.topic].add(_digest(m.data))
    out = {}
    for topic, node in WITNESSED.items():
        seen = [(t, d) for t, d in witness.seen[topic] if t < cutoff_mono]
        missing = [t for t, d in seen if d not in in_bag[topic]]
        near_restart = [t for t in missing if any(0 <= t - r <= grace_s for r in restarts.get(node, []))]
        out[topic] = {
            "witnessed": len(seen),
            "in_bag": len(seen) - len(missing),
            "lost": len(missing) - len(near_restart),
            "missing_near_a_restart": len(near_restart),
        }
    return out


def goals_reached(goals_sent: list[dict], witness: Witness, t0_mono: float, kills: list[dict] = (),
                  tolerance_m: float = 0.15) -> list[dict]:
    """Each goal sent, with whether the planner reported it reached before the next was sent
    (``reached``; a planner killed meanwhile forgets its goal and reports nothing), whether
    ``/odom`` came within ``tolerance_m`` of it (``robot_within_tolerance``), and when it was
    not reached the nodes killed meanwhile (a restarted sim starts the robot afresh)."""
    out = []
    for i, g in enumerate(goals_sent):
        start = t0_mono + g["t_s"]
        end = t0_mono + goals_sent[i + 1]["t_s"] if i + 1 < len(goals_sent) else float("inf")
        hits = [msg for t, msg in witness.reached if start <= t < end]
        gx, gy = g["goal"][0], g["goal"][1]
        near = any(start <= t < end and ((x - gx) ** 2 + (y - gy) ** 2) ** 0.5 <= tolerance_m
                   for t, x, y in witness.odom)
        row = {**g, "reached": bool(hits), "robot_within_tolerance": near, "status": hits[0] if hits else ""}
        if not hits:
            row["killed_meanwhile"] = [k["module"] for k in kills if start <= k["t_mono"] < end]
        out.append(row)
    return out
