"""Soak: run the full bringup for a while; report each node's CPU and RSS over time,
restarts, and message drops per topic.

    python benchmarks/soak.py [--duration 600] [--sample 5] [--out DIR]
                              [--goal X Y YAW ...] [--goal-period 60] [--config FILE]
                              [--only NODE ...] [--ref COMMIT] [--name NAME]
                              [--chaos [--chaos-period 60] [--seed 0]]

The robot is kept busy: the goals (default: 1 m ahead in the default world, then back to the
start) are sent in turn, one every ``--goal-period`` seconds from the 30th second on, so the
soak covers walking, mapping as the view changes and replanning, not a robot standing still.
A node's CPU and RSS include its child processes (the sim's render workers).

Real time: ``rtf`` is simulated seconds (``/clock``) over wall seconds, over the whole run and
from the first goal on (``rtf_walking``); every topic's rate is given per wall second and per
simulated second (messages over the span of ``/clock`` they arrived in); ``targets`` checks
the stack's budget: rtf >= 1.0 paced to the wall clock, ``/depth`` >= 9 and ``/faces`` >= 9
per simulated second (the 10 Hz head pair). Short runs: ``--duration 90``.

CPU per simulated second (``cpu_s_per_sim_s``): each node's CPU time (user + system, psutil,
its child processes included) from the first goal on (without goals: from the 30th second),
over the simulated seconds ``/clock`` advanced meanwhile; what the stack costs for each
second it simulates, which on a loaded machine moves far less than the rates per wall second
do. ``--ref COMMIT`` runs the bringup of that commit's tree (``git archive``), so that a
before/after pair is measured with the same script in the same session; ``--name`` names the
results file.

Reference: flat memory. For each node the JSON holds the RSS at the start of the second
minute (after warm-up) and at the end, their ratio and the least-squares slope [MiB/min];
CPU is the mean and p90 of the per-sample CPU percent. Per topic: messages received by a
monitor subscriber, the mean rate, and gaps (an interval above 3x the median interval counts
the messages that should have been there); nodes' own counters named ``dropped*`` or
``unmatched*`` (and rejected input, goals reached, plans) on /diagnostics are reported beside. A PNG plots RSS and CPU over time.

``--chaos`` (see ``chaos.py``): the bringup records every topic into a bag, a random node is
SIGKILLed every ``--chaos-period`` seconds from 15 s before the second goal (with the default
periods, 60 s both, each kill comes 15 s before a goal, which then meets a stack that has just
recovered), the recorder itself is SIGKILLed 15 s before the end,
and the bag is rebuilt with ``ntuhr bag recover``. The JSON's ``chaos`` part lists the kills,
the restarts bringup reported, per reliable topic the messages a witness subscriber got before
the last flush and how many of them the bag lost (reference: 0), and each goal reached or not.
Written to ``benchmarks/results/soak_chaos.json``.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import emit, out_dir, summary  # noqa: E402

#: /diagnostics counters reported (prefixes): losses, rejected input, and what the robot did
COUNTERS = ("dropped", "unmatched", "unplaced", "bad_input", "frames", "stale", "real_time_overruns", "goals_reached", "plans", "replans", "obstacle_contacts", "camera_frames")
NODE_RX = re.compile(r"-m\s+(ntuhr_[a-z_]+\.[a-z_]+)")


def node_processes(root_pid: int):
    import psutil

    out = {}
    try:
        children = psutil.Process(root_pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return out
    for p in children:
        try:
            cmd = " ".join(p.cmdline())
        except psutil.Error:
            continue
        m = NODE_RX.search(cmd)
        if m:
            out[m.group(1)] = p
    return out


def export_tree(commit: str, dest: Path) -> Path:
    """The repository's tree at ``commit``, exported to ``dest`` (replaced)."""
    import shutil

    root = Path(__file__).resolve().parent.parent
    shutil.rmtree(dest, ignore_errors=True)
    dest.mkdir(parents=True)
    archive = subprocess.run(["git", "archive", commit], cwd=root, capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


class Monitor:
    """Counts messages per topic and collects diagnostics counters (own rclpy context)."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        from ntuhr_bringup.bag_ros import import_message_type

        self._import = import_message_type
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("ntuhr_soak_monitor", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.times: dict[str, list[float]] = {}
        self.sim_times: dict[str, list[float]] = {}  # the latest /clock [s] when each message came
        self.clock: list[tuple[float, float]] = []  # (wall, sim) per /clock message
        self.sim_now = float("nan")
        self.counters: dict[str, dict[str, int]] = {}
        self.status: dict[str, dict] = {}
        self.behind: dict[str, int] = {}  # statuses that said "cannot keep the rate", per node
        self.subs = {}
        from rosgraph_msgs.msg import Clock

        self.node.create_subscription(Clock, "/clock", self._clock, 100)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diag, 50)
        self.node.create_timer(1.0, self._discover)
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._spin, daemon=True)
        self._t.start()

    def _clock(self, msg):
        self.sim_now = msg.clock.sec + msg.clock.nanosec * 1e-9
        self.clock.append((time.monotonic(), self.sim_now))

    def _arrived(self, topic: str) -> None:
        self.times[topic].append(time.monotonic())
        self.sim_times[topic].append(self.sim_now)

    def rtf(self, from_wall: float | None = None) -> float | None:
        """Sim seconds over wall seconds of the /clock messages (from ``from_wall`` on)."""
        c = [(w, s) for w, s in self.clock if from_wall is None or w >= from_wall]
        if len(c) < 2 or c[-1][0] <= c[0][0]:
            return None
        return (c[-1][1] - c[0][1]) / (c[-1][0] - c[0][0])

    def _spin(self):
        while not self._stop.is_set():
            self.ex.spin_once(timeout_sec=0.1)

    def _discover(self):
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subs or topic in ("/rosout", "/parameter_events") or len(types) != 1:
                continue
            try:
                cls = self._import(types[0])
            except Exception:
                continue
            self.times[topic] = []
            self.sim_times[topic] = []
            qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
            self.subs[topic] = self.node.create_subscription(
                cls, topic, lambda _m, t=topic: self._arrived(t), qos, raw=True
            )

    def _diag(self, msg):
        for s in msg.status:
            # the last status of each node, with the rates it says it reaches (ntuhr_bringup.rate)
            rates = {kv.key: kv.value for kv in s.values if kv.key.endswith(("_rate_hz", "_expected_hz", "rtf", "_wait_s"))}
            level = int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level)
            self.status[s.name] = {"level": level, "message": s.message, **rates}
            if level >= 1 and "cannot keep the rate" in s.message:
                self.behind[s.name] = self.behind.get(s.name, 0) + 1
            for kv in s.values:
                if kv.key.startswith(COUNTERS):
                    try:
                        self.counters.setdefault(s.name, {})[kv.key] = int(float(kv.value))
                    except ValueError:
                        pass

    def close(self):
        import rclpy

        self._stop.set()
        self._t.join(timeout=2)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)

    def topic_report(self) -> dict:
        rep = {}
        for topic, ts in self.times.items():
            t = np.asarray(ts)
            if t.size < 3:
                rep[topic] = {"received": int(t.size)}
                continue
            dt = np.diff(t)
            med = float(np.median(dt))
            gaps = dt[dt > 3 * med]
            missing = int(np.sum(np.round(gaps / med) - 1)) if med > 0 else 0
            st = np.asarray(self.sim_times[topic])
            st = st[np.isfinite(st)]
            sim_span = float(st[-1] - st[0]) if st.size >= 2 else 0.0
            rep[topic] = {
                "received": int(t.size),
                "rate_hz": float((t.size - 1) / (t[-1] - t[0])) if t[-1] > t[0] else 0.0,
                "per_wall_s": float((t.size - 1) / (t[-1] - t[0])) if t[-1] > t[0] else 0.0,
                "per_sim_s": float((st.size - 1) / sim_span) if sim_span > 0 else None,
                "median_interval_s": med,
                "gaps": int(gaps.size),
                "estimated_dropped": missing,
            }
        return rep


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=600.0, help="seconds of bringup")
    ap.add_argument("--sample", type=float, default=5.0, help="seconds between samples")
    ap.add_argument("--out", default=None)
    ap.add_argument("--goal", type=float, nargs=3, action="append", default=None, metavar=("X", "Y", "YAW"),
                    help="a goal of the tour (repeat; default: 1 0 0 and 0 0 0)")
    ap.add_argument("--goal-period", type=float, default=60.0, help="seconds between goals")
    ap.add_argument("--no-goals", action="store_true", help="leave the robot standing")
    ap.add_argument("--config", default=None)
    ap.add_argument("--only", nargs="+", default=None, metavar="NODE", help="start only these nodes (bringup --only)")
    ap.add_argument("--chaos", action="store_true", help="SIGKILL a random node every --chaos-period, record and check a bag")
    ap.add_argument("--chaos-period", type=float, default=60.0, help="seconds between kills")
    ap.add_argument("--seed", type=int, default=0, help="which node is killed when (--chaos)")
    ap.add_argument("--ref", default=None, metavar="COMMIT",
                    help="run the bringup of this commit's tree (exported with git archive), for a before/after pair")
    ap.add_argument("--name", default=None, help="results file name (default: soak, soak_chaos with --chaos)")
    args = ap.parse_args()

    import psutil

    from ntuhr_bringup.env import child_environment

    out = out_dir(args.out, "soak")
    env = child_environment()
    cwd = None
    if args.ref:
        # every node bringup starts imports that tree's code: ``python -m`` puts the working
        # directory first on sys.path, so the bringup runs in the tree too
        cwd = export_tree(args.ref, out / "ref_tree")
        env["PYTHONPATH"] = str(cwd)
        # and that tree's own Fast DDS profile (the default one is set by this tree's env.py)
        from ntuhr_bringup.env import LOOPBACK_PROFILE

        if env.get("FASTRTPS_DEFAULT_PROFILES_FILE") == str(LOOPBACK_PROFILE):
            theirs = cwd / LOOPBACK_PROFILE.relative_to(Path(__file__).resolve().parent.parent)
            if theirs.is_file():
                env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(theirs)
    cmd = [sys.executable, "-m", "ntuhr_bringup.cli", "bringup", "--duration", str(args.duration)]
    if args.config:
        cmd += ["--config", args.config]
    if args.only:
        cmd += ["--only", *args.only]
    chaos = witness = None
    bag = out / "chaos_bag"
    if args.chaos:
        import shutil

        from chaos import Chaos, Witness

        shutil.rmtree(bag, ignore_errors=True)
        cmd += ["--record", str(bag)]
        chaos = Chaos(args.seed, args.chaos_period, first_at_s=30.0 + args.goal_period - 15.0)
        witness = Witness()
        recorder_killed_at = None
    log_path = out / "bringup.log"
    log = open(log_path, "w")
    proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    monitor = Monitor()
    t0_mono = time.monotonic()
    samples: dict[str, list[tuple[float, float, float]]] = {}
    tracked: dict[int, psutil.Process] = {}  # cpu_percent needs the same object between samples
    # CPU seconds per simulated second: each process's CPU time (user + system) since the
    # previous sample, summed per node while the robot walks, over the /clock span they cover
    cpu_seen: dict[int, float] = {}
    cpu_walk: dict[str, float] = {}
    sim_walk: list[float] = []  # /clock [s] at the samples from the first goal on
    t0 = time.monotonic()
    load_start = list(os.getloadavg())
    first_goal_wall: float | None = None
    tour = [] if args.no_goals else (args.goal or [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    goals_sent: list[dict] = []
    next_goal_at = 30.0
    try:
        while proc.poll() is None:
            now = time.monotonic() - t0
            # from the first goal on (without goals: from the 30th second on)
            measuring = first_goal_wall is not None or (not tour and now >= 30.0)
            for name, p in node_processes(proc.pid).items():
                cpu = rss = 0.0
                try:
                    family = [p, *p.children(recursive=True)]
                except psutil.Error:
                    continue
                used = 0.0
                for q in family:
                    try:
                        with q.oneshot():
                            rss += q.memory_info().rss / 2**20
                            cpu += tracked.setdefault(q.pid, q).cpu_percent(None)
                            t = q.cpu_times()
                    except psutil.Error:
                        continue
                    total = t.user + t.system
                    used += total - cpu_seen.get(q.pid, 0.0 if measuring else total)
                    cpu_seen[q.pid] = total
                samples.setdefault(name, []).append((now, cpu, rss))
                if measuring and sim_walk:
                    cpu_walk[name] = cpu_walk.get(name, 0.0) + used
            if measuring:
                sim_walk.append(monitor.sim_now)
            if tour and next_goal_at <= now < args.duration - 5.0:  # not into the stop
                goal = tour[len(goals_sent) % len(tour)]
                res = subprocess.run([sys.executable, "-m", "ntuhr_bringup.cli", "goal", *map(str, goal)], env=env,
                                     timeout=60, capture_output=True, text=True)
                goals_sent.append({"t_s": round(now, 1), "goal": goal, "accepted": res.returncode == 0})
                if first_goal_wall is None:
                    first_goal_wall = time.monotonic()
                next_goal_at += args.goal_period
            if chaos is not None:
                chaos.maybe_kill(now, time.monotonic(), node_processes(proc.pid))
                if recorder_killed_at is None and now >= args.duration - 15.0:
                    from chaos import kill_recorder

                    recorder_killed_at = kill_recorder(proc.pid) or time.monotonic()
            sys.stderr.write(f"\rsoak {now:6.0f}/{args.duration:.0f} s, {len(samples)} nodes")
            sys.stderr.flush()
            time.sleep(args.sample)
    except KeyboardInterrupt:
        os.killpg(proc.pid, signal.SIGINT)
    finally:
        proc.wait(timeout=30)
        monitor.close()
        if witness is not None:
            witness.close()
        log.close()
    sys.stderr.write("\n")
    text = log_path.read_text()
    restarts = {}
    for m in re.finditer(r"\[bringup\] (\w+) exited with code (-?\d+): restarting", text):
        restarts[m.group(1)] = restarts.get(m.group(1), 0) + 1

    nodes = {}
    for name, rows in samples.items():
        a = np.asarray(rows)
        warm = a[a[:, 0] >= min(60.0, a[-1, 0] / 2)]
        slope = float(np.polyfit(warm[:, 0] / 60.0, warm[:, 2], 1)[0]) if len(warm) >= 3 else 0.0
        nodes[name] = {
            "rss_mib_start": float(warm[0, 2]) if len(warm) else float(a[0, 2]),
            "rss_mib_end": float(a[-1, 2]),
            "rss_growth_ratio": float(a[-1, 2] / warm[0, 2]) if len(warm) else 1.0,
            "rss_slope_mib_per_min": slope,
            "cpu_percent": summary(a[1:, 1]) if len(a) > 1 else {},
            "samples": len(a),
        }
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for name, rows in samples.items():
            a = np.asarray(rows)
            ax0.plot(a[:, 0], a[:, 2], label=name.split(".")[0])
            ax1.plot(a[:, 0], a[:, 1], label=name.split(".")[0])
        ax0.set_ylabel("RSS [MiB]")
        ax1.set_ylabel("CPU [%]")
        ax1.set_xlabel("time [s]")
        ax0.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "soak.png", dpi=110)
    except Exception as exc:  # a plot is a convenience; the JSON is the result
        print(f"plot failed: {exc}", file=sys.stderr)
    chaos_report = None
    if chaos is not None:
        from chaos import check_bag, goals_reached, recover

        rec = recover(bag, env)
        restarts_at: dict[str, list[float]] = {}
        for k in chaos.kills:
            restarts_at.setdefault(k["module"].split(".")[0].removeprefix("ntuhr_"), []).append(k["t_mono"])
        # the witnessed topics' publishers by node name: sim (description), mapping, planner
        by_node = {"sim": restarts_at.get("description", []), "mapping": restarts_at.get("vision", []),
                   "planner": restarts_at.get("planning", [])}
        # the bringup may have ended before the recorder's kill (a node out of restarts stops it)
        ended_early = recorder_killed_at is None
        last_flush = (time.monotonic() if ended_early else recorder_killed_at) - 2.0
        topics = check_bag(bag, witness, last_flush, by_node, grace_s=20.0) if rec["ok"] else {}
        goals = goals_reached(goals_sent, witness, t0_mono, chaos.kills)
        chaos_report = {
            "seed": args.seed,
            "period_s": args.chaos_period,
            "kills": [{k: v for k, v in kill.items() if k != "t_mono"} for kill in chaos.kills],
            "recorder_killed_at_s": None if ended_early else round(recorder_killed_at - t0_mono, 1),
            "bringup_ended_before_the_recorder_kill": ended_early,
            "recovery": {k: v for k, v in rec.items() if k != "topics"},
            "topics": topics,
            "lost_before_last_flush": sum(v["lost"] for v in topics.values()),
            "reference": "0 messages lost before the last flush (the witness's messages older than 2 s at the recorder's kill)",
            "goals": goals,
            "goals_reached": sum(g["reached"] for g in goals),
            "goals_with_the_robot_there": sum(g["robot_within_tolerance"] for g in goals),
        }
    topics = monitor.topic_report()

    def sim_rate(topic: str):
        return topics.get(topic, {}).get("per_sim_s")

    rtf_all, rtf_walk = monitor.rtf(), monitor.rtf(first_goal_wall)
    sim_span = (sim_walk[-1] - sim_walk[0]) if len(sim_walk) >= 2 else float("nan")
    cpu_per_sim_s = {n: round(c / sim_span, 4) for n, c in sorted(cpu_walk.items())} if sim_span > 0 else {}
    if cpu_per_sim_s:
        cpu_per_sim_s["total"] = round(sum(cpu_per_sim_s.values()), 4)
    cams = [t for t in topics if t.startswith("/stereo/") and t.endswith("image_raw")]
    targets = {
        "rtf_paced_at_least_1": {"value": rtf_walk if rtf_walk is not None else rtf_all,
                                 "met": (rtf_walk if rtf_walk is not None else (rtf_all or 0.0)) >= 0.99},
        "depth_per_sim_s_at_least_9": {"value": sim_rate("/depth"), "met": (sim_rate("/depth") or 0.0) >= 9.0},
        "faces_per_sim_s_at_least_9": {"value": sim_rate("/faces"), "met": (sim_rate("/faces") or 0.0) >= 9.0},
    }
    emit(
        {
            "benchmark": "soak",
            "tree": args.ref or "this commit",
            "duration_s": args.duration,
            "rtf": rtf_all,
            "rtf_walking": rtf_walk,
            "rates_per_sim_s": {t: sim_rate(t) for t in ("/clock", "/depth", "/faces", "/map", "/footsteps", *cams)},
            "rates_per_wall_s": {t: topics.get(t, {}).get("per_wall_s")
                                 for t in ("/clock", "/depth", "/faces", "/map", "/footsteps", *cams)},
            "targets": targets,
            "cpu_s_per_sim_s": cpu_per_sim_s,
            "cpu_s_per_sim_s_span": {"sim_s": sim_span, "samples": len(sim_walk)},
            "loadavg_start": load_start,
            "loadavg_end": list(os.getloadavg()),
            "bringup_exit_code": proc.returncode,
            "reference": "flat memory: rss_growth_ratio 1.0, slope 0 MiB/min",
            "ratio": {n: v["rss_growth_ratio"] for n, v in nodes.items()},
            "nodes": nodes,
            "restarts": restarts,
            "goals": goals_sent,
            "goals_reached": sum(c.get("goals_reached", 0) for c in monitor.counters.values()),
            "topics": topics,
            "node_counters": monitor.counters,
            "node_status": monitor.status,
            "rate_warnings": monitor.behind,
            "plot": str(out / "soak.png"),
            "log": str(log_path),
            **({"chaos": chaos_report} if chaos_report is not None else {}),
        },
        name=args.name or ("soak_chaos" if chaos_report is not None else "soak"),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
